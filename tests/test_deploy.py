"""The deployment files, checked without Docker or Slurm: ``docker-compose.yml`` parsed as YAML
(Flower exists, needs basic-auth credentials and refuses to start without them, and is neither
started nor published by default), and the Slurm script's directives and its refusal to start
without the shared broker and database."""

from __future__ import annotations

import os
import subprocess
from typing import Any

import pytest
import yaml

from tests.kit import ROOT

pytestmark = pytest.mark.unit

SBATCH = ROOT / "deploy" / "slurm" / "hypodyn-workers.sbatch"


def _compose() -> dict[str, Any]:
    doc: dict[str, Any] = yaml.safe_load((ROOT / "docker-compose.yml").read_text())
    return doc


def test_flower_needs_credentials_and_is_not_published_by_default() -> None:
    services = _compose()["services"]
    flower = services["flower"]
    assert flower["profiles"] == ["monitoring"]  # `docker compose up` does not start it
    assert flower["environment"]["FLOWER_BASIC_AUTH"] == "${FLOWER_BASIC_AUTH:-}"
    for port in flower.get("ports", []):  # with the profile: the Docker host's loopback only
        assert str(port).startswith("127.0.0.1:"), port
    published = [name for name, s in services.items()
                 if s.get("ports") and "monitoring" not in s.get("profiles", [])]
    assert published == ["api"], published  # nothing but the API by default

    # the guard of its command, as the container's /bin/sh runs it (compose turns $$ into $)
    script = flower["command"][0].replace("$$", "$").split("exec celery", 1)[0] + "echo started"
    assert flower["entrypoint"] == ["/bin/sh", "-c"]
    env = {"PATH": os.environ["PATH"]}
    refused = subprocess.run(["/bin/sh", "-c", script], env={**env, "FLOWER_BASIC_AUTH": ""},
                             capture_output=True, text=True, timeout=10, check=False)
    assert refused.returncode == 1 and refused.stdout == ""
    assert refused.stderr == "set FLOWER_BASIC_AUTH=user:password\n"
    allowed = subprocess.run(["/bin/sh", "-c", script], env={**env, "FLOWER_BASIC_AUTH": "a:b"},
                             capture_output=True, text=True, timeout=10, check=False)
    assert allowed.returncode == 0 and allowed.stdout == "started\n"


def test_the_slurm_script_forwards_termination_and_requires_its_settings() -> None:
    text = SBATCH.read_text()
    directives = [line for line in text.splitlines() if line.startswith("#SBATCH ")]
    assert "#SBATCH --signal=B:TERM@120" in directives
    assert any(d.startswith("#SBATCH --array=") for d in directives)
    assert "\nexec hypodyn worker " in text  # the worker replaces the shell: it gets the TERM
    assert subprocess.run(["bash", "-n", str(SBATCH)], timeout=10, check=False).returncode == 0

    env = {"PATH": os.environ["PATH"], "HOME": os.environ.get("HOME", "/")}
    missing = subprocess.run(["bash", str(SBATCH)], env=env, capture_output=True, text=True,
                             timeout=10, check=False)
    assert missing.returncode != 0
    assert "set HYPODYN_BROKER_URL to the broker of the hypodyn API" in missing.stderr
    no_db = subprocess.run(["bash", str(SBATCH)], env={**env, "HYPODYN_BROKER_URL": "redis://x"},
                           capture_output=True, text=True, timeout=10, check=False)
    assert no_db.returncode != 0
    assert "set HYPODYN_DATABASE_URL to the database of the hypodyn API" in no_db.stderr
