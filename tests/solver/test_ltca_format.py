"""The neutral LTCA format (solver.ltca.format): exact round trip, sniffing, strict validation.

Fixture: 11×41 teeth, two drive load cases (50 and 300 N·m), 8 roll angles over one mesh cycle
2π/11, pairs −1, 0, 1 (pair −1 in contact at roll_index 0-3, pair 1 at 4-7, pair 0 always), three
cells per pair and roll, normals near the reference line of action, so they are drive-positive for
the reference design (gear frame = global frame, Z_g = +z). Load case 0 has no cell areas, load
case 1 has them.

CSV layout of ``dumps_csv(fixture)``: 8 metadata lines, the header on row 9, load case 0 on rows
10-57 and load case 1 on rows 58-105; within a load case rows are ordered by roll, then pair, then
cell (so row 10 + 6 k + 3 (pair slot) + c).
"""

from __future__ import annotations

import csv
import io
import itertools
import json
import math
import re
from collections.abc import Callable
from typing import Any

import numpy as np
import pytest
from hypothesis import assume, given, settings
from hypothesis import strategies as st

from solver.errors import LtcaFormatError, Problem
from solver.ltca.data import COAST, DRIVE, ContactCells, LtcaData, LtcaLoadCase, LtcaSource
from solver.ltca.format import (
    dumps_csv,
    dumps_json,
    loads,
    loads_csv,
    loads_json,
    validate,
)
from solver.reference import reference_design
from tests.kit import ROOT

pytestmark = pytest.mark.unit

N_P, N_G, N_ROLL = 11, 41, 8
PITCH = 2.0 * math.pi / N_P
POINT = np.array([0.091105, 0.012804, 0.020])
LOA = np.array([0.433904, 0.882777, 0.180090])
FACE = np.cross(LOA, [0.0, 0.0, 1.0]) / np.linalg.norm(np.cross(LOA, [0.0, 0.0, 1.0]))
HEADER_ROW, FIRST_ROW, CASE1_ROW = 9, 10, 58
DESIGN = reference_design()


def _load_case(torque: float, with_area: bool, seed: int) -> LtcaLoadCase:
    rng = np.random.default_rng(seed)
    pairs = np.array([-1, 0, 1])
    te_unloaded = np.full((N_ROLL, 3), np.nan)
    ri, pair, pos, nrm = [], [], [], []
    for k in range(N_ROLL):
        for p in (-1, 0) if k < 4 else (0, 1):
            te_unloaded[k, p + 1] = 1e-5 * rng.random()
            for s in (-1.0, 0.0, 1.0):
                ri.append(k)
                pair.append(p)
                shift = 0.01 * s * FACE + 0.002 * (p + 0.1 * k) * LOA
                pos.append(POINT + shift + 1e-4 * rng.random(3))
                n = LOA + 0.02 * rng.standard_normal(3)
                nrm.append(n / np.linalg.norm(n))
    n_cells = len(ri)
    force = torque * (1.0 + rng.random(n_cells))
    area = 1e-6 * (1.0 + rng.random(n_cells)) if with_area else None
    cells = ContactCells(np.array(ri), np.array(pair), np.full(n_cells, DRIVE), np.array(pos),
                         np.array(nrm), force, area)
    roll = 0.1 + np.arange(N_ROLL) * (PITCH / N_ROLL)
    te_loaded = 1e-4 * (1.0 + 0.1 * rng.random(N_ROLL))
    return LtcaLoadCase(torque, roll, te_loaded, pairs, te_unloaded, cells)


def make_data() -> LtcaData:
    source = LtcaSource("toy-ltca", "0.3", "synthetic fixture\nsecond line")
    return LtcaData(N_P, N_G, (_load_case(50.0, False, 1), _load_case(300.0, True, 2)), source)


DATA = make_data()
CSV = dumps_csv(DATA)
JSON = dumps_json(DATA)


# -- helpers ---------------------------------------------------------------------------------


def assert_same(a: LtcaData, b: LtcaData) -> None:
    """Every array bit for bit (tobytes also tells -0.0 from 0.0 and compares NaN exactly)."""
    assert (a.teeth_pinion, a.teeth_gear, a.source) == (b.teeth_pinion, b.teeth_gear, b.source)
    assert len(a.load_cases) == len(b.load_cases)
    for x, y in zip(a.load_cases, b.load_cases, strict=True):
        assert repr(x.pinion_torque) == repr(y.pinion_torque)
        for name in ("roll_angles", "te_loaded", "pairs", "te_unloaded"):
            u, v = getattr(x, name), getattr(y, name)
            assert (u.dtype, u.shape, u.tobytes()) == (v.dtype, v.shape, v.tobytes()), name
        for name in ("roll_index", "pair", "flank", "position", "normal", "force", "area"):
            u, v = getattr(x.cells, name), getattr(y.cells, name)
            assert (u is None) == (v is None), name
            if u is not None:
                assert (u.dtype, u.shape, u.tobytes()) == (v.dtype, v.shape, v.tobytes()), name


def problems_of(load: Callable[..., LtcaData], text: str, **kwargs: Any) -> list[Problem]:
    with pytest.raises(LtcaFormatError) as info:
        load(text, **kwargs)
    return info.value.problems


def locations(problems: list[Problem]) -> list[str]:
    return [p.location for p in problems]


def one_problem(problems: list[Problem], location: str, fragment: str) -> None:
    """Exactly one problem, at ``location``, whose message contains ``fragment``."""
    assert len(problems) == 1, problems
    assert problems[0].location == location
    assert fragment in problems[0].message, problems[0].message


def edit_csv(text: str, change: Callable[[int, dict[str, str]], dict[str, str] | None],
             columns: list[str] | None = None) -> str:
    """Rewrite the data rows: ``change(row_number, fields)`` returns new fields or None (drop)."""
    lines = text.split("\n")
    head = [line for line in lines if line.startswith("#")]
    body = lines[len(head):]
    reader = csv.DictReader(io.StringIO("\n".join(body)))
    out = io.StringIO()
    writer = csv.DictWriter(out, columns or list(reader.fieldnames or []), lineterminator="\n")
    writer.writeheader()
    for n, row in enumerate(reader, start=len(head) + 2):
        new = change(n, dict(row))
        if new is not None:
            writer.writerow(new)
    return "\n".join(head) + "\n" + out.getvalue()


def set_fields(rows: dict[int, dict[str, str]]) -> Callable[[int, dict[str, str]],
                                                             dict[str, str] | None]:
    return lambda n, row: {**row, **rows.get(n, {})}


def where(load_case: int, roll: int | None = None,
          pair: int | None = None) -> Callable[[dict[str, str]], bool]:
    def match(row: dict[str, str]) -> bool:
        return (int(row["load_case"]) == load_case
                and (roll is None or int(row["roll_index"]) == roll)
                and (pair is None or int(row["pair"]) == pair))
    return match


def json_doc() -> dict[str, Any]:
    doc: dict[str, Any] = json.loads(JSON)
    return doc


# -- round trip ------------------------------------------------------------------------------


def test_fixture_is_valid_with_and_without_design() -> None:
    assert validate(DATA) == []
    assert validate(DATA, DESIGN) == []


def test_csv_round_trip_is_bit_exact() -> None:
    assert_same(loads_csv(CSV, DESIGN), DATA)


def test_json_round_trip_is_bit_exact() -> None:
    assert_same(loads_json(JSON, DESIGN), DATA)


@pytest.mark.parametrize("load, text", [(loads_csv, CSV), (loads_json, JSON)])
def test_round_trip_keeps_nan_unloaded_te_and_absent_area(
    load: Callable[[str], LtcaData], text: str
) -> None:
    back = load(text)
    te0 = back.load_cases[0].te_unloaded
    assert np.isnan(te0[:4, 2]).all() and np.isnan(te0[4:, 0]).all()
    assert np.isfinite(te0[:, 1]).all()
    assert back.load_cases[0].cells.area is None
    assert back.load_cases[1].cells.area is not None
    assert back.source.notes == "synthetic fixture\nsecond line"


def test_csv_layout_is_one_row_per_cell_after_metadata() -> None:
    assert edit_csv(CSV, lambda n, row: row) == CSV  # the helper below keeps rows in place
    lines = CSV.split("\n")
    assert lines[0] == "# format: hypodyn-ltca 1"
    assert lines[3] == ("# units: length=m, area=m^2, force=N, pressure=Pa, torque=N*m, "
                        "roll_angle=rad, te=rad")
    assert lines[HEADER_ROW - 1].startswith("load_case,pinion_torque,roll_index,roll_angle,")
    assert len([line for line in lines if line]) == HEADER_ROW + 2 * 48
    first = lines[FIRST_ROW - 1].split(",")
    assert first[:3] == ["0", "50.0", "0"] and first[-1] == ""  # load case 0 has no area


def test_loaders_sort_load_cases_by_torque() -> None:
    swapped = edit_csv(CSV, lambda n, row: {**row, "pinion_torque": "500.0"}
                       if row["load_case"] == "0" else row)
    torques = [lc.pinion_torque for lc in loads_csv(swapped).load_cases]
    assert torques == [300.0, 500.0]
    doc = json_doc()
    doc["load_cases"].reverse()
    assert [lc.pinion_torque for lc in loads_json(json.dumps(doc)).load_cases] == [50.0, 300.0]


def test_csv_force_from_pressure_and_area() -> None:
    columns = [*CSV.split("\n")[HEADER_ROW - 1].split(","), "pressure"]

    def to_pressure(n: int, row: dict[str, str]) -> dict[str, str]:
        if row["load_case"] != "1":
            return row
        return {**row, "force": "", "pressure": repr(float(row["force"]) / float(row["area"]))}

    back = loads_csv(edit_csv(CSV, to_pressure, columns))
    cells, want = back.load_cases[1].cells, DATA.load_cases[1].cells
    assert want.area is not None and cells.area is not None
    assert np.array_equal(cells.area, want.area)
    assert np.array_equal(cells.force, (want.force / want.area) * want.area)
    np.testing.assert_allclose(cells.force, want.force, rtol=1e-15)
    assert_same(LtcaData(N_P, N_G, back.load_cases[:1], back.source),
                LtcaData(N_P, N_G, DATA.load_cases[:1], DATA.source))


def test_json_force_from_pressure_and_area() -> None:
    doc = json_doc()
    cells = doc["load_cases"][1]["cells"]
    cells["pressure"] = [f / a for f, a in zip(cells.pop("force"), cells["area"], strict=True)]
    back = loads_json(json.dumps(doc)).load_cases[1].cells
    assert back.area is not None
    assert np.array_equal(back.force, np.array(cells["pressure"]) * np.array(cells["area"]))


def test_declared_non_si_units_are_converted_on_entry() -> None:
    units = "length=mm, area=mm^2, force=N, pressure=MPa, torque=N*m, roll_angle=deg, te=urad"
    scale = {"x": 1e3, "y": 1e3, "z": 1e3, "area": 1e6, "roll_angle": 180 / math.pi,
             "te_loaded": 1e6, "te_unloaded": 1e6}

    def convert(n: int, row: dict[str, str]) -> dict[str, str]:
        return {**row, **{k: repr(float(row[k]) * s) for k, s in scale.items() if row[k]}}

    text = edit_csv(CSV, convert).replace(CSV.split("\n")[3], f"# units: {units}")
    back = loads_csv(text, DESIGN)
    for got, want in zip(back.load_cases, DATA.load_cases, strict=True):
        np.testing.assert_allclose(got.cells.position, want.cells.position, rtol=1e-14)
        np.testing.assert_allclose(got.roll_angles, want.roll_angles, rtol=1e-14)
        np.testing.assert_allclose(got.te_unloaded, want.te_unloaded, rtol=1e-14)
        assert np.array_equal(got.cells.force, want.cells.force)
    assert back.load_cases[1].cells.area is not None
    np.testing.assert_allclose(back.load_cases[1].cells.area, DATA.load_cases[1].cells.area,
                               rtol=1e-14)


def test_loads_sniffs_json_and_csv() -> None:
    assert_same(loads("\n  \t" + JSON), DATA)
    assert_same(loads("\ufeff" + CSV), DATA)
    assert_same(loads(CSV.replace("\n", "\r\n")), DATA)
    with pytest.raises(LtcaFormatError, match="format"):
        loads("load_case,pinion_torque\n")  # not JSON, so read as CSV


def test_dumps_refuse_invalid_data_with_in_memory_locations() -> None:
    unsorted = LtcaData(N_P, N_G, DATA.load_cases[::-1], DATA.source)
    for dump in (dumps_csv, dumps_json):
        with pytest.raises(LtcaFormatError) as info:
            dump(unsorted)
        assert locations(info.value.problems) == ["load_cases[1].pinion_torque"]
        assert "ascending" in info.value.problems[0].message


def test_dumps_csv_refuses_source_text_it_cannot_write_but_json_keeps_it() -> None:
    data = LtcaData(N_P, N_G, DATA.load_cases, LtcaSource("tool name ", " v1", "a\n b"))
    with pytest.raises(LtcaFormatError) as info:
        dumps_csv(data)
    assert locations(info.value.problems) == ["source.tool", "source.version", "source.notes"]
    assert loads_json(dumps_json(data)).source == data.source


@st.composite
def ltca_data(draw: st.DrawFn) -> LtcaData:
    """Random valid data: any finite floats, -0.0, subnormals, 1-3 load cases, areas or not."""
    finite = st.floats(allow_nan=False, allow_infinity=False)
    teeth = draw(st.integers(5, 60))
    torques = sorted(draw(st.lists(finite.filter(lambda t: t != 0.0), min_size=1, max_size=3)))
    assume(all(b - a > 1e-9 * max(1.0, abs(b)) for a, b in itertools.pairwise(torques)))
    cases = []
    for torque in torques:
        n_roll = draw(st.integers(1, 5))
        pairs = np.array(sorted(draw(st.sets(st.integers(-3, 3), min_size=1, max_size=3))))
        n = draw(st.integers(n_roll, 12))
        extra = n - n_roll
        ri = np.array([*range(n_roll), *draw(st.lists(st.integers(0, n_roll - 1),
                                                     min_size=extra, max_size=extra))])
        col = np.array([*(np.arange(n_roll) % pairs.size).tolist(),
                        *draw(st.lists(st.integers(0, pairs.size - 1),
                                       min_size=extra, max_size=extra))])
        has = np.zeros((n_roll, pairs.size), dtype=bool)
        has[ri, col] = True
        seed = draw(st.integers(0, 2**32 - 1))
        rng = np.random.default_rng(seed)
        vec = np.add(rng.standard_normal((n, 3)), [3.0, 0.0, 0.0])
        values = draw(st.lists(finite, min_size=n_roll + n, max_size=n_roll + n))
        te0 = np.where(has, rng.standard_normal(has.shape) * 1e-5, np.nan)
        phi0 = draw(st.floats(-10.0, 10.0))
        force = np.abs(np.array(values[n_roll:], dtype=np.float64))
        force[np.arange(n_roll)] += 1.0  # every roll angle carries load
        area = np.abs(rng.standard_normal(n)) if draw(st.booleans()) else None
        cells = ContactCells(ri, pairs[col], rng.integers(0, 2, n), rng.standard_normal((n, 3)),
                             vec / np.linalg.norm(vec, axis=1)[:, None], force, area)
        roll = phi0 + np.arange(n_roll) * (2 * math.pi / teeth / n_roll)
        keep = np.isin(np.arange(pairs.size), col)
        te0 = te0[:, keep]
        cases.append(LtcaLoadCase(torque, roll, np.array(values[:n_roll]), pairs[keep], te0, cells))
    notes = draw(st.sampled_from(["", "one line", "two\nlines", "µ-accurate\n\nblank between"]))
    return LtcaData(teeth, teeth + 5, tuple(cases), LtcaSource("hypothesis", "1.0", notes))


@settings(max_examples=40, deadline=None)
@given(ltca_data())
def test_round_trip_property(data: LtcaData) -> None:
    assert validate(data) == []
    assert_same(loads_csv(dumps_csv(data)), data)
    assert_same(loads_json(dumps_json(data)), data)


def test_the_specification_examples_are_valid_and_agree() -> None:
    spec = (ROOT / "docs" / "ltca-format.md").read_text("utf-8")
    blocks = dict(re.findall(r"```(csv|json)\n(.*?)```", spec, flags=re.DOTALL))
    from_csv, from_json = loads(blocks["csv"], DESIGN), loads(blocks["json"], DESIGN)
    assert_same(from_csv, from_json)
    lc = from_csv.load_cases[0]
    assert (lc.pinion_torque, lc.n_roll, lc.pairs.tolist(), len(lc.cells)) == (300.0, 2, [0, 1], 5)
    assert np.isnan(lc.te_unloaded[1, 1]) and lc.cells.area is not None
    assert dumps_csv(from_csv) == blocks["csv"] and dumps_json(from_json) == blocks["json"]


# -- CSV: metadata and header ----------------------------------------------------------------


@pytest.mark.parametrize("line, fragment", [
    ("# format: other-ltca 1", "format is 'other-ltca', expected 'hypodyn-ltca'"),
    ("# format: hypodyn-ltca 2", "unsupported format version 2"),
    ("# format: hypodyn-ltca", "expected the metadata line '# format: hypodyn-ltca 1', got"),
])
def test_csv_wrong_format_line(line: str, fragment: str) -> None:
    problems = problems_of(loads_csv, CSV.replace("# format: hypodyn-ltca 1", line))
    one_problem(problems, "row 1, column format", fragment)


def test_csv_without_format_line_stops_there() -> None:
    problems = problems_of(loads_csv, CSV.replace("# format: hypodyn-ltca 1\n", ""))
    assert locations(problems) == ["row 1, column format"]
    assert "is this a hypodyn-ltca file?" in problems[0].message


def test_csv_empty_file() -> None:
    one_problem(problems_of(loads_csv, "  \n\n"), "row 1, column format", "empty file")


def test_csv_header_without_rows() -> None:
    text = "\n".join(CSV.split("\n")[:HEADER_ROW]) + "\n"
    one_problem(problems_of(loads_csv, text), f"row {FIRST_ROW}, column load_case", "no data rows")


def test_csv_missing_and_bad_metadata_are_all_reported() -> None:
    lines = CSV.split("\n")
    lines[1] = "# teeth_pinion: eleven"
    lines[2] = "# colour: blue"
    lines[4] = "# source_version: 2"  # drops source_tool, duplicates source_version
    problems = problems_of(loads_csv, "\n".join(lines))
    assert [(p.location, p.message.split(";")[0]) for p in problems] == [
        ("row 1, column teeth_gear", "missing metadata line '# teeth_gear: <integer>'"),
        ("row 1, column source_tool", "no source tool: name the program that produced the data"),
        ("row 2, column teeth_pinion", "teeth_pinion must be an integer, got 'eleven'"),
        ("row 3, column colour", "unknown metadata line '# colour: blue'"),
        ("row 6, column source_version", "duplicate metadata line (first in row 5)"),
    ]


@pytest.mark.parametrize("units, fragment", [
    ("length=in, area=m^2, force=N, pressure=Pa, torque=N*m, roll_angle=rad, te=rad",
     "unsupported length unit 'in'; accepted: m, mm"),
    ("length=m, area=m^2, force=N, pressure=Pa, torque=N*m, roll_angle=rad",
     "no unit declared for te (SI: te=rad)"),
    ("length=m, area=m^2, force=N, pressure=Pa, torque=N*m, roll_angle=rad, te=rad, mass=kg",
     "unknown quantity 'mass'"),
])
def test_csv_units(units: str, fragment: str) -> None:
    text = CSV.replace(CSV.split("\n")[3], f"# units: {units}")
    one_problem(problems_of(loads_csv, text), "row 4, column units", fragment)


def test_csv_unknown_and_missing_columns() -> None:
    header = CSV.split("\n")[HEADER_ROW - 1]
    text = CSV.replace(header, header.replace(",nz,", ",foo,"))
    problems = problems_of(loads_csv, text)
    assert [(p.location, p.message.split(";")[0]) for p in problems] == [
        (f"row {HEADER_ROW}, column foo", "unknown column 'foo'"),
        (f"row {HEADER_ROW}, column nz", "missing required column"),
    ]


# -- CSV: values -----------------------------------------------------------------------------


@pytest.mark.parametrize("column, value, fragment", [
    ("x", "abc", "'abc' is not a number"),
    ("x", "1_000", "'1_000' is not a number"),
    ("force", "nan", "'nan' is not finite"),
    ("te_loaded", "-inf", "'-inf' is not finite"),
    ("y", "1e999", "'1e999' is not finite (out of range)"),
    ("roll_index", "2.0", "'2.0' is not an integer"),
    ("pair", "", "missing value"),
    ("flank", "Drive", "flank must be 'drive' or 'coast', got 'Drive'"),
    ("load_case", "-1", "-1 is negative"),
])
def test_csv_unparsable_values(column: str, value: str, fragment: str) -> None:
    text = edit_csv(CSV, set_fields({12: {column: value}}))
    one_problem(problems_of(loads_csv, text), f"row 12, column {column}", fragment)


def test_csv_non_unit_normal() -> None:
    text = edit_csv(CSV, set_fields({14: {"nx": "0.5", "ny": "0.5", "nz": "0.5"}}))
    one_problem(problems_of(loads_csv, text), "row 14, column nx",
                "normal (0.5, 0.5, 0.5) has length 0.866025404; it must be a unit vector")


def test_csv_negative_force_and_area() -> None:
    text = edit_csv(CSV, set_fields({15: {"force": "-2.5"}, 60: {"area": "-1e-6"}}))
    problems = problems_of(loads_csv, text)
    assert locations(problems) == ["row 15, column force", "row 60, column area"]
    assert "force -2.5 N is negative" in problems[0].message
    assert "area -1e-06 m^2 is negative" in problems[1].message


def test_csv_pressure_rules() -> None:
    columns = [*CSV.split("\n")[HEADER_ROW - 1].split(","), "pressure"]
    rows = {
        60: {"force": "", "pressure": "-3.0"},  # negative pressure
        61: {"pressure": "1.0"},  # force 1 disagrees with pressure × area ≈ 1e-6
        62: {"force": "", "area": "", "pressure": "1.0"},  # pressure without area
        63: {"force": "", "area": ""},  # no force at all
    }
    problems = problems_of(loads_csv, edit_csv(CSV, set_fields(rows), columns))
    assert [(p.location, p.message.split(";")[0].split(" (")[0]) for p in problems] == [
        ("row 60, column pressure", "pressure -3 Pa is negative"),
        ("row 61, column force", problems[1].message.split(" (")[0]),
        ("row 62, column pressure", "pressure given without area"),
        ("row 63, column force", "no force: give force, or pressure and area"),
    ]
    assert "disagrees with pressure × area" in problems[1].message


def test_csv_area_for_some_cells_only() -> None:
    text = edit_csv(CSV, set_fields({70: {"area": ""}}))
    one_problem(problems_of(loads_csv, text), "row 70, column area",
                "area given for 47 of 48 cells; give it for every cell of the load case or for "
                "none")


def test_csv_wrong_number_of_fields_and_late_metadata() -> None:
    lines = CSV.split("\n")
    lines[11] = lines[11] + ",7"
    lines[12] = "# late: comment"
    problems = problems_of(loads_csv, "\n".join(lines))
    assert locations(problems) == ["row 12, column area", "row 13, column load_case"]
    assert problems[0].message == "the row has 17 fields, the header has 16"
    assert problems[1].message == "metadata lines must come before the header row"


# -- CSV: roll angles and repeated values ----------------------------------------------------


def test_csv_missing_roll_angle() -> None:
    text = edit_csv(CSV, lambda n, row: None if where(0, roll=3)(row) else row)
    one_problem(problems_of(loads_csv, text), f"row {FIRST_ROW}, column roll_index",
                "missing roll angles: roll_index 3 absent in load case 0")


def test_csv_missing_last_roll_angle_is_caught_by_the_grid() -> None:
    text = edit_csv(CSV, lambda n, row: None if where(1, roll=7)(row) else row)
    problems = problems_of(loads_csv, text)
    assert locations(problems) == [f"row {CASE1_ROW + 6}, column roll_angle"]
    assert "uniform over exactly one mesh cycle" in problems[0].message
    assert "the step implies 8 roll angles per mesh cycle but 7 are given" in problems[0].message


def test_csv_roll_grid_including_the_endpoint() -> None:
    def regrid(n: int, row: dict[str, str]) -> dict[str, str]:
        if row["load_case"] != "0":
            return row
        return {**row, "roll_angle": repr(0.1 + int(row["roll_index"]) * PITCH / 7)}

    problems = problems_of(loads_csv, edit_csv(CSV, regrid))
    assert locations(problems) == [f"row {FIRST_ROW + 6}, column roll_angle"]
    assert "includes the endpoint" in problems[0].message


def test_csv_non_uniform_roll_angles() -> None:
    def shift(n: int, row: dict[str, str]) -> dict[str, str]:
        return {**row, "roll_angle": "0.25"} if where(0, roll=2)(row) else row

    problems = problems_of(loads_csv, edit_csv(CSV, shift))
    assert locations(problems) == [f"row {FIRST_ROW + 12}, column roll_angle"]
    assert "roll_index 2 is 0.25 rad, expected 0.242799666 rad" in problems[0].message


@pytest.mark.parametrize("row, column, fragment", [
    (FIRST_ROW + 1, "te_loaded", "given in row 10 for roll_index 0, load case 0"),
    (FIRST_ROW + 1, "te_unloaded", "given in row 10 for roll_index 0, pair -1, load case 0"),
    (CASE1_ROW + 5, "pinion_torque", f"from 300.0 given in row {CASE1_ROW} for load case 1"),
    (FIRST_ROW + 2, "roll_angle", "given in row 10 for roll_index 0, load case 0"),
])
def test_csv_repeated_values_must_agree(row: int, column: str, fragment: str) -> None:
    text = edit_csv(CSV, set_fields({row: {column: "0.125"}}))
    problems = problems_of(loads_csv, text)
    assert locations(problems) == [f"row {row}, column {column}"]
    assert problems[0].message.startswith(f"{column} 0.125 differs from ")
    assert fragment in problems[0].message


def test_csv_duplicate_load_case() -> None:
    text = edit_csv(CSV, lambda n, row: {**row, "pinion_torque": "50.0"}
                    if row["load_case"] == "1" else row)
    one_problem(problems_of(loads_csv, text), f"row {CASE1_ROW}, column pinion_torque",
                "duplicate load case: pinion torque 50 N·m is also that of load case 0")


def test_csv_load_case_without_cells() -> None:
    text = edit_csv(CSV, lambda n, row: {**row, "load_case": "2"}
                    if row["load_case"] == "1" else row)
    one_problem(problems_of(loads_csv, text), f"row {FIRST_ROW}, column load_case",
                "load case 1 has no cells (load_case values must run 0..2 without gaps)")


# -- checks against the design ---------------------------------------------------------------


def test_csv_flipped_normals_need_the_design() -> None:
    def flip(n: int, row: dict[str, str]) -> dict[str, str]:
        if not where(0, roll=1, pair=0)(row):
            return row
        return {**row, **{k: repr(-float(row[k])) for k in ("nx", "ny", "nz")}}

    text = edit_csv(CSV, flip)
    assert loads_csv(text).load_cases[0].n_roll == N_ROLL  # no frame, no orientation check
    problems = problems_of(loads_csv, text, design=DESIGN)
    one_problem(problems, f"row {FIRST_ROW + 9}, column nx",
                "drive-flank cells of pair 0 at roll_index 1: Σ f n·(Z_g × (r − O_g)) = -")
    assert "must be > 0" in problems[0].message


def test_csv_coast_flank_normals_must_turn_the_gear_backwards() -> None:
    text = edit_csv(CSV, lambda n, row: {**row, "flank": "coast"} if where(1, roll=5, pair=1)(row)
                    else row)
    problems = problems_of(loads_csv, text, design=DESIGN)
    one_problem(problems, f"row {CASE1_ROW + 33}, column nx", "coast-flank cells of pair 1")
    assert "must be < 0" in problems[0].message


def test_csv_teeth_must_match_the_design() -> None:
    text = CSV.replace("# teeth_gear: 41", "# teeth_gear: 43")
    assert loads_csv(text).teeth_gear == 43
    one_problem(problems_of(loads_csv, text, design=DESIGN), "row 3, column teeth_gear",
                "teeth_gear is 43 but the design has 41")


def test_csv_positions_in_mm_declared_as_m() -> None:
    def to_mm(n: int, row: dict[str, str]) -> dict[str, str]:
        return {**row, **{k: repr(1e3 * float(row[k])) for k in "xyz"}}

    text = edit_csv(CSV, to_mm)
    problems = problems_of(loads_csv, text, design=DESIGN)
    assert locations(problems) == [f"row {FIRST_ROW}, column x", f"row {CASE1_ROW}, column x"]
    assert "48 of 48 cell positions lie farther than 0.7113 m" in problems[0].message
    assert "mm written as m?" in problems[0].message


# -- several problems at once ----------------------------------------------------------------


def test_csv_reports_every_problem_in_file_order() -> None:
    rows = {20: {"force": "-1"}, 12: {"flank": "tip"}, 14: {"nx": "2.0"},
            80: {"te_loaded": "0.5"}}
    problems = problems_of(loads_csv, edit_csv(CSV, set_fields(rows)))
    assert locations(problems) == ["row 12, column flank", "row 14, column nx",
                                   "row 20, column force", "row 80, column te_loaded"]
    with pytest.raises(LtcaFormatError, match=r"invalid LTCA data \(4 problems\)"):
        loads_csv(edit_csv(CSV, set_fields(rows)))


def test_one_bad_cell_rejects_the_whole_file() -> None:
    text = edit_csv(CSV, set_fields({100: {"ny": "7"}}))
    one_problem(problems_of(loads, text), "row 100, column nx", "has length 7.0")
    assert len(loads_csv(CSV).load_cases) == 2  # the same file without that cell loads


# -- JSON ------------------------------------------------------------------------------------


def test_json_syntax_error_and_non_object() -> None:
    one_problem(problems_of(loads_json, '{"format": '), "line 1, column 12", "invalid JSON")
    one_problem(problems_of(loads_json, "[1, 2]"), "(root)", "expected an object, got [1, 2]")


@pytest.mark.parametrize("change, location, fragment", [
    (lambda d: d.pop("teeth_gear"), "teeth_gear", "missing key 'teeth_gear'"),
    (lambda d: d.update(extra=1), "extra", "unknown key 'extra'"),
    (lambda d: d.update(version=2), "version", "unsupported format version 2"),
    (lambda d: d.update(version=True), "version", "unsupported format version True"),
    (lambda d: d.update(format="x"), "format", "format is 'x', expected 'hypodyn-ltca'"),
    (lambda d: d["units"].update(te="mrad"), "units.te", "unsupported te unit 'mrad'"),
    (lambda d: d["source"].pop("tool"), "source.tool", "no source tool"),
    (lambda d: d.update(teeth_pinion=11.0), "teeth_pinion", "expected an integer, got 11.0"),
    (lambda d: d.update(load_cases=[]), "load_cases", "no load cases"),
])
def test_json_metadata(change: Callable[[dict[str, Any]], object], location: str,
                       fragment: str) -> None:
    doc = json_doc()
    change(doc)
    one_problem(problems_of(loads_json, json.dumps(doc)), location, fragment)


def test_json_duplicate_key() -> None:
    text = JSON.replace('"teeth_gear": 41', '"teeth_gear": 41, "teeth_gear": 40')
    one_problem(problems_of(loads_json, text), "teeth_gear", "duplicate key 'teeth_gear'")


def _cells(doc: dict[str, Any], i: int) -> dict[str, Any]:
    cells: dict[str, Any] = doc["load_cases"][i]["cells"]
    return cells


@pytest.mark.parametrize("change, location, fragment", [
    (lambda d: _cells(d, 0)["normal"].__setitem__(17, [0.6, 0.6, 0.6]),
     "load_cases[0].cells.normal[17]", "has length 1.03923048"),
    (lambda d: _cells(d, 0)["normal"].__setitem__(3, [1.0, 0.0]),
     "load_cases[0].cells.normal[3]", "expected [x, y, z], got [1.0, 0.0]"),
    (lambda d: _cells(d, 0)["position"][5].__setitem__(2, "0.1"),
     "load_cases[0].cells.position[5][2]", 'expected a number, got "0.1"'),
    (lambda d: _cells(d, 1)["force"].__setitem__(3, -1.0),
     "load_cases[1].cells.force[3]", "force -1 N is negative"),
    (lambda d: _cells(d, 1)["force"].__setitem__(3, math.nan),
     "load_cases[1].cells.force[3]", "NaN is not finite"),
    (lambda d: _cells(d, 0)["flank"].__setitem__(5, "heel"),
     "load_cases[0].cells.flank[5]", "flank must be 'drive' or 'coast', got 'heel'"),
    (lambda d: _cells(d, 0)["pair"].__setitem__(5, 1.5),
     "load_cases[0].cells.pair[5]", "expected an integer, got 1.5"),
    (lambda d: _cells(d, 0)["force"].pop(),
     "load_cases[0].cells.force", "has 47 entries, cells.roll_index has 48"),
    (lambda d: _cells(d, 0).pop("force"),
     "load_cases[0].cells", "no force: give cells.force, or cells.pressure and cells.area"),
    (lambda d: _cells(d, 0).update(colour=[]), "load_cases[0].cells.colour", "unknown key"),
    (lambda d: d["load_cases"][0]["roll_angles"].__setitem__(2, "x"),
     "load_cases[0].roll_angles[2]", 'expected a number, got "x"'),
    (lambda d: d["load_cases"][0]["te_loaded"].pop(),
     "load_cases[0].te_loaded", "has 7 values, roll_angles has 8"),
    (lambda d: d["load_cases"][0]["te_unloaded"][0].__setitem__(1, None),
     "load_cases[0].te_unloaded[0][1]", "it must be finite because the pair has contact cells"),
    (lambda d: d["load_cases"][0]["te_unloaded"][0].__setitem__(2, 1e-6),
     "load_cases[0].te_unloaded[0][2]", "pair 1 has no contact cells at roll_index 0"),
    (lambda d: d["load_cases"][0]["te_unloaded"][6].pop(),
     "load_cases[0].te_unloaded[6]", "has 2 values, pairs has 3"),
    (lambda d: d["load_cases"][1].update(pinion_torque=50.0),
     "load_cases[1].pinion_torque", "duplicate load case"),
    (lambda d: d["load_cases"][1].update(pinion_torque=0),
     "load_cases[1].pinion_torque", "must be finite and non-zero"),
    (lambda d: d["load_cases"][0]["pairs"].append(4),
     "load_cases[0].te_unloaded[0]", "has 3 values, pairs has 4"),
])
def test_json_load_case_values(change: Callable[[dict[str, Any]], object], location: str,
                               fragment: str) -> None:
    doc = json_doc()
    change(doc)
    problems = problems_of(loads_json, json.dumps(doc))
    assert location in locations(problems), problems
    assert fragment in problems[locations(problems).index(location)].message


def test_json_load_case_without_cells() -> None:
    doc = json_doc()
    doc["load_cases"][0]["cells"] = {k: [] for k in _cells(doc, 0)}
    problems = problems_of(loads_json, json.dumps(doc))
    assert ("load_cases[0].cells", "the load case has no contact cells") in [
        (p.location, p.message) for p in problems]


def test_json_flipped_normals_with_design() -> None:
    doc = json_doc()
    cells = _cells(doc, 1)
    for k in range(3):  # the three cells of pair -1 at roll_index 0
        cells["normal"][k] = [-x for x in cells["normal"][k]]
    one_problem(problems_of(loads_json, json.dumps(doc), design=DESIGN),
                "load_cases[1].cells.normal[0]", "drive-flank cells of pair -1 at roll_index 0")


def test_json_reports_parse_and_semantic_problems_together() -> None:
    doc = json_doc()
    _cells(doc, 0)["flank"][2] = "up"  # load case 0 does not parse: only its cells are checked
    _cells(doc, 0)["normal"][4] = [1.0, 1.0, 0.0]
    doc["load_cases"][1]["roll_angles"][3] += 0.01  # load case 1 parses: all its checks run
    problems = problems_of(loads_json, json.dumps(doc))
    assert locations(problems) == ["load_cases[0].cells.flank[2]", "load_cases[0].cells.normal[4]",
                                   "load_cases[1].roll_angles[3]"]


# -- validate() on in-memory data ------------------------------------------------------------


def _replace_case(data: LtcaData, i: int, **changes: Any) -> LtcaData:
    lc = data.load_cases[i]
    fields = {name: getattr(lc, name) for name in
              ("pinion_torque", "roll_angles", "te_loaded", "pairs", "te_unloaded", "cells")}
    cases = list(data.load_cases)
    cases[i] = LtcaLoadCase(**{**fields, **changes})
    return LtcaData(data.teeth_pinion, data.teeth_gear, tuple(cases), data.source)


def test_validate_locates_problems_by_attribute_path() -> None:
    lc = DATA.load_cases[0]
    te0 = lc.te_unloaded.copy()
    te0[1, 2] = 2e-6  # pair 1 has no cells at roll_index 1
    normal = lc.cells.normal.copy()
    normal[4] *= 1.1
    cells = ContactCells(lc.cells.roll_index, lc.cells.pair, lc.cells.flank, lc.cells.position,
                         normal, lc.cells.force)
    problems = validate(_replace_case(DATA, 0, te_unloaded=te0, cells=cells))
    assert locations(problems) == ["load_cases[0].cells.normal[4]",
                                   "load_cases[0].te_unloaded[1][2]"]


def test_validate_roll_and_pair_coverage() -> None:
    lc = DATA.load_cases[1]
    keep = lc.cells.roll_index != 6
    te0 = lc.te_unloaded.copy()
    te0[6] = np.nan
    data = _replace_case(DATA, 1, cells=lc.cells.select(keep), te_unloaded=te0,
                         pairs=lc.pairs)
    problems = validate(data)
    assert [(p.location, p.message) for p in problems] == [
        ("load_cases[1].roll_angles[6]", "missing roll angles: roll_index 6 has no contact cells")]
    wide = _replace_case(DATA, 0, pairs=np.array([-1, 0, 1, 2]),
                         te_unloaded=np.column_stack([lc.te_unloaded, np.full(N_ROLL, np.nan)]))
    assert locations(validate(wide)) == ["load_cases[0].pairs[3]"]


def test_validate_index_problems_stop_the_dependent_checks() -> None:
    lc = DATA.load_cases[0]
    pair = lc.cells.pair.copy()
    pair[7] = 5
    cells = ContactCells(lc.cells.roll_index, pair, lc.cells.flank, lc.cells.position,
                         lc.cells.normal, lc.cells.force)
    problems = validate(_replace_case(DATA, 0, cells=cells), DESIGN)
    assert [(p.location, p.message) for p in problems] == [
        ("load_cases[0].cells.pair[7]", "pair 5 is not listed in pairs [-1, 0, 1]")]


def test_validate_zero_force_roll_and_bad_flank_code() -> None:
    lc = DATA.load_cases[0]
    force = np.where(lc.cells.roll_index == 2, 0.0, lc.cells.force)
    flank = lc.cells.flank.copy()
    flank[0] = 3
    cells = ContactCells(lc.cells.roll_index, lc.cells.pair, flank, lc.cells.position,
                         lc.cells.normal, force)
    problems = validate(_replace_case(DATA, 0, cells=cells))
    assert [(p.location, p.message) for p in problems] == [
        ("load_cases[0].cells.flank[0]", "flank code 3 is neither DRIVE (0) nor COAST (1)"),
        ("load_cases[0].roll_angles[2]",
         "all contact forces at roll_index 2 are zero; a loaded mesh needs Σ f > 0"),
    ]


def test_validate_header_problems() -> None:
    data = LtcaData(N_P, 0, DATA.load_cases, LtcaSource(tool=" "))
    assert [(p.location, p.message.split(":")[0]) for p in validate(data, DESIGN)] == [
        ("teeth_gear", "teeth_gear must be a positive integer, got 0"),
        ("source.tool", "no source tool"),
    ]
    assert validate(LtcaData(N_P, N_G, ())) == [Problem("load_cases", "no load cases")]


def test_validate_coast_load_case_with_coast_normals() -> None:
    lc = DATA.load_cases[0]
    cells = ContactCells(lc.cells.roll_index, lc.cells.pair, np.full(len(lc.cells), COAST),
                         lc.cells.position, -lc.cells.normal, lc.cells.force)
    coast = _replace_case(DATA, 0, pinion_torque=-50.0, cells=cells)
    assert validate(coast, DESIGN) == []
    assert_same(loads_json(dumps_json(coast), DESIGN), coast)


# -- hostile input: duplicated cells, header text, nesting depth (issue 11) ------------------

DUPLICATE_CELL = ("duplicate cell: the same roll_index, pair, flank and position as the cell at "
                  "{}; give each contact cell once")


def test_csv_duplicated_cell_is_refused_naming_both_rows() -> None:
    lines = CSV.split("\n")  # row R is lines[R - 1]: row 12 again, as row 15
    text = "\n".join([*lines[:14], lines[11], *lines[14:]])
    problems = problems_of(loads_csv, text)
    assert problems == [Problem("row 15, column x", DUPLICATE_CELL.format("row 12"))]


def test_json_duplicated_cell_is_refused_naming_both_cells() -> None:
    doc = json_doc()
    cells = _cells(doc, 1)
    for key in cells:  # cell 7 again, as cell 48
        cells[key].append(cells[key][7])
    problems = problems_of(loads_json, json.dumps(doc))
    assert problems == [Problem("load_cases[1].cells.position[48]",
                                DUPLICATE_CELL.format("load_cases[1].cells.position[7]"))]


def test_validate_reports_duplicated_cells() -> None:
    cells = DATA.load_cases[0].cells
    twice = np.concatenate([np.arange(len(cells)), [2]])
    doubled = ContactCells(*(getattr(cells, n)[twice] for n in
                             ("roll_index", "pair", "flank", "position", "normal", "force")), None)
    data = _replace_case(DATA, 0, cells=doubled)
    assert validate(data) == [Problem(f"load_cases[0].cells.position[{len(cells)}]",
                                      DUPLICATE_CELL.format("load_cases[0].cells.position[2]"))]


def test_same_position_on_another_flank_or_pair_is_not_a_duplicate() -> None:
    cells = DATA.load_cases[0].cells
    flank = cells.flank.copy()
    position = cells.position.copy()
    position[1] = position[0]  # same roll and pair, same position, other flank: a distinct cell
    flank[1] = COAST
    moved = ContactCells(cells.roll_index, cells.pair, flank, position, cells.normal,
                         cells.force, None)
    assert not [p for p in validate(_replace_case(DATA, 0, cells=moved))
                if "duplicate" in p.message]


@pytest.mark.parametrize("key, value, message", [
    ("source_tool", "t" * 201, "source tool is 201 characters long, more than the limit of 200"),
    ("source_version", "v" * 101,
     "source version is 101 characters long, more than the limit of 100"),
    ("source_tool", "to\x00ol", "source tool contains the control character U+0000 at position "
                                "2; control characters are not allowed"),
    ("source_notes", "a\x1bb", "source notes contains the control character U+001B at position "
                               "1; control characters other than tab and line breaks are not "
                               "allowed"),
])
def test_csv_header_text_is_bounded_and_clean(key: str, value: str, message: str) -> None:
    lines = CSV.split("\n")
    row = next(k for k, line in enumerate(lines) if line.startswith(f"# {key}:"))
    lines[row] = f"# {key}: {value}"
    extra = lines[row + 1:] if key != "source_notes" else [
        x for x in lines[row + 1:] if not x.startswith("# source_notes:")]
    text = "\n".join([*lines[:row + 1], *extra])
    assert problems_of(loads_csv, text) == [Problem(f"row {row + 1}, column {key}", message)]


def test_json_header_text_is_bounded_and_clean() -> None:
    doc = json_doc()
    doc["source"] = {"tool": "x" * 201, "version": "1\x00", "notes": "tab\tand\nlines pass"}
    assert problems_of(loads_json, json.dumps(doc)) == [
        Problem("source.tool", "source tool is 201 characters long, more than the limit of 200"),
        Problem("source.version", "source version contains the control character U+0000 at "
                                  "position 1; control characters are not allowed")]


def test_json_nested_too_deeply_is_a_located_problem_not_a_recursion_error() -> None:
    text = '{"format": "hypodyn-ltca",\n "units": ' + "[" * 990 + "]" * 990 + "}"
    assert problems_of(loads_json, text) == [Problem(
        "line 2, column 26", "invalid JSON: arrays and objects nested more than 16 levels deep "
                             "(a hypodyn-ltca file needs 6)")]
    assert problems_of(loads, text)[0].location == "line 2, column 26"


def test_brackets_inside_json_strings_do_not_count_as_nesting() -> None:
    doc = json_doc()
    doc["source"]["notes"] = "[" * 100 + '"{' * 20
    assert loads_json(json.dumps(doc)).source.notes == doc["source"]["notes"]
