"""The run content key (service.reuse.content_key): what changes it and what does not."""

from __future__ import annotations

import pytest

from service.reuse import content_key
from service.studies import variant_of
from service.study_spec import StudySpec
from solver.reference import reference_design

pytestmark = pytest.mark.unit

SPEC = StudySpec.model_validate({
    "mesh": {"kind": "builtin"},
    "analysis": {"kind": "nltv", "sweep": {"start_hz": 600, "stop_hz": 3000, "n": 4}}})


def _key(spec: StudySpec = SPEC, version: str = "1.0",
         parameters: dict[str, float] | None = None) -> str:
    variant = variant_of(reference_design(), dict(parameters or {}))
    return content_key(variant=variant, mesh=spec.mesh, analysis=spec.analysis,
                       ltca_content_hash="ab" * 32 if spec.mesh.kind == "ltca" else None,
                       version=version)


def test_equal_inputs_give_equal_keys_and_the_solver_version_is_part_of_it() -> None:
    key = _key()
    assert len(key) == 64 and int(key, 16) >= 0
    assert _key() == key
    assert _key(parameters={"backlash": reference_design().backlash}) == key  # same variant
    assert _key(version="1.1") != key  # a new solver invalidates every stored run


def test_design_mesh_and_analysis_change_the_key_and_the_name_does_not() -> None:
    key = _key()
    assert _key(parameters={"backlash": 1.2e-4}) != key
    assert _key(parameters={"operating.pinion_torque": 123.0}) != key
    body = SPEC.model_dump(mode="json")
    assert _key(StudySpec.model_validate({**body, "name": "other", "reuse": False})) == key
    other_sweep = {**body, "analysis": {**body["analysis"], "record_cycles": 16}}
    assert _key(StudySpec.model_validate(other_sweep)) != key
    assert _key(StudySpec.model_validate({**body, "mesh": {"kind": "builtin",
                                                           "model": "single"}})) != key
    ltca = StudySpec.model_validate({**body, "mesh": {
        "kind": "ltca", "ltca_dataset_id": "00000000-0000-0000-0000-000000000001"}})
    assert _key(ltca) != key


def test_an_ltca_source_needs_its_content_hash() -> None:
    ltca = StudySpec.model_validate({**SPEC.model_dump(mode="json"), "mesh": {
        "kind": "ltca", "ltca_dataset_id": "00000000-0000-0000-0000-000000000001"}})
    with pytest.raises(ValueError, match="needs the dataset's content hash"):
        content_key(variant=reference_design(), mesh=ltca.mesh, analysis=ltca.analysis,
                    version="1.0")
