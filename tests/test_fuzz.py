"""Fuzz suite: malformed files of every format (a seeded corpus, ``fuzz_corpus.py``) and
property-based tests of the public calls. Every input is either accepted or refused with one
of isfgrasp's own errors; no case allocates 1 GiB; a failed command leaves existing outputs
untouched. (The long run over >= 1,000 inputs is ``benchmarks/bench_fuzz.py``.)"""

from __future__ import annotations

import json
import logging
import math
import tracemalloc
from pathlib import Path
from typing import Any

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st
from hypothesis.extra import numpy as hnp

import isfgrasp as ig
from fuzz_corpus import FORMATS, corpus, run_library, seed_files, write_case
from isfgrasp.cli import main
from isfgrasp.errors import InputError, IsfgraspError
from isfgrasp.settings import FIT_FIELDS, PLAN_FIELDS, config_from_dict, load_config
from isfgrasp.validate import check_outputs

GiB = 1024**3
CASES = corpus(seed=10, per_format=6)


@pytest.fixture(autouse=True)
def _quiet(caplog: pytest.LogCaptureFixture) -> None:
    caplog.set_level(logging.ERROR)


def test_seed_files_are_valid(tmp_path: Path) -> None:
    """The corpus starts from files every reader accepts (so mutations test the checks)."""
    for fmt, data in seed_files().items():
        path = write_case(tmp_path / fmt, fmt, data)
        assert run_library(fmt, path) == ("ok", ""), fmt


@pytest.mark.parametrize(("i", "fmt"), [(i, f) for i, (f, _) in enumerate(CASES)],
                         ids=[f"{i}-{f}" for i, (f, _) in enumerate(CASES)])
def test_malformed_file_gives_only_package_errors(tmp_path: Path, i: int, fmt: str) -> None:
    path = write_case(tmp_path, fmt, CASES[i][1])
    tracemalloc.start()
    try:
        outcome, detail = run_library(fmt, path)
        peak = tracemalloc.get_traced_memory()[1]
    finally:
        tracemalloc.stop()
    assert outcome in ("ok", "error"), detail
    if outcome == "error":
        assert "\n" not in detail
    assert peak < GiB


@pytest.mark.parametrize("fmt", [f for f in FORMATS if f.startswith(("mesh", "cloud"))])
def test_failed_plan_leaves_existing_outputs(tmp_path: Path, fmt: str) -> None:
    """The command line on a truncated file: exit 2, one line, earlier outputs unchanged and
    no temporary file left beside them."""
    path = write_case(tmp_path, fmt, seed_files()[fmt][:40])
    out, png = tmp_path / "out" / "g.json", tmp_path / "out" / "g.png"
    out.parent.mkdir()
    out.write_text("earlier")
    png.write_text("earlier")
    assert main(["plan", str(path), "--gripper", "flat", "-o", str(out), "--image",
                 str(png)]) == 2
    assert out.read_text() == png.read_text() == "earlier"
    assert sorted(p.name for p in out.parent.iterdir()) == ["g.json", "g.png"]


# ------------------------------------------------------------------------ properties

weird = st.one_of(st.none(), st.booleans(), st.integers(-(2**70), 2**70),
                  st.floats(allow_nan=True, allow_infinity=True), st.text(max_size=8),
                  st.lists(st.floats(-10, 10), max_size=4))


@settings(max_examples=150, deadline=None)
@given(st.dictionaries(st.sampled_from(sorted(PLAN_FIELDS)), weird, max_size=4),
       st.dictionaries(st.sampled_from(sorted(FIT_FIELDS)), weird, max_size=3))
def test_any_settings_validate_or_raise_input_error(plan: dict[str, Any],
                                                    fit: dict[str, Any]) -> None:
    data = dict(plan)
    if fit:
        data["fit"] = fit
    try:
        cfg = config_from_dict(data)
    except InputError as e:
        assert e.field is not None and "\n" not in str(e)
        return
    cfg.validate()  # accepted settings are valid settings
    for k, v in plan.items():
        got = getattr(cfg, k)
        assert got == (tuple(v) if isinstance(v, list) else v) or (
            v == "none" and got is None)


@settings(max_examples=60, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(hnp.arrays(np.float64, st.tuples(st.integers(0, 40), st.integers(1, 7)),
                  elements=st.floats(allow_nan=True, allow_infinity=True, width=64)),
       st.floats(allow_nan=True, allow_infinity=True))
def test_any_array_is_a_cloud_or_an_object_format_error(points: np.ndarray,
                                                        scale: float) -> None:
    try:
        obj = ig.object_from_points(points, scale=scale)
    except InputError:
        return
    assert obj.points.shape == points.shape and np.isfinite(obj.points).all()
    try:
        ig.prepare_object(obj)
    except InputError:
        pass


json_values = st.recursive(
    st.one_of(st.none(), st.booleans(), st.integers(), st.floats(), st.text(max_size=5)),
    lambda c: st.lists(c, max_size=4) | st.dictionaries(st.text(max_size=6), c, max_size=4),
    max_leaves=20)


@settings(max_examples=150, deadline=None, suppress_health_check=[HealthCheck.too_slow,
                                                                   HealthCheck.function_scoped_fixture])
@given(json_values, st.sampled_from(["format", "object", "gripper", "grasps", "settings"]))
def test_any_json_is_a_grasps_file_or_a_grasp_file_error(tmp_path: Path, value: Any,
                                                         key: str) -> None:
    doc = json.loads(seed_files()["grasps.json"])
    doc[key] = value
    p = tmp_path / "g.json"
    p.write_text(json.dumps(doc))
    try:
        out = ig.read_grasps(p)
    except IsfgraspError as e:
        assert "\n" not in str(e)
        return
    for g in out["grasps"]:
        assert np.isfinite(np.asarray(g["pose"], dtype=float)).all()


@settings(max_examples=100, deadline=None, suppress_health_check=[
    HealthCheck.function_scoped_fixture])
@given(st.text(max_size=40))
def test_output_paths_are_checked_without_creating_anything(tmp_path: Path, name: str) -> None:
    before = sorted(tmp_path.rglob("*"))
    try:
        check_outputs(**{"-o": tmp_path / name})
    except InputError as e:
        assert "\n" not in str(e)
    except ValueError:  # a NUL byte: Python itself refuses the path
        assert "\x00" in name
    assert sorted(tmp_path.rglob("*")) == before


@settings(max_examples=60, deadline=None, suppress_health_check=[
    HealthCheck.function_scoped_fixture])
@given(st.dictionaries(st.text(min_size=1, max_size=10), weird, max_size=3))
def test_any_toml_settings_file(tmp_path: Path, table: dict[str, Any]) -> None:
    def value(v: Any) -> str:
        if isinstance(v, float) and not math.isfinite(v):
            return "nan" if v != v else ("inf" if v > 0 else "-inf")
        return json.dumps(v) if v is not None else '"none"'

    text = "\n".join(f"{json.dumps(k)} = {value(v)}" for k, v in table.items())
    p = tmp_path / "s.toml"
    p.write_text(text)
    try:
        load_config(p)
    except InputError as e:
        assert "\n" not in str(e)
