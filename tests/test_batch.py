"""``magcal batch`` (CONTRACTS 7): a generated study of several sessions, every output, a rerun
that changes nothing, one refused unit listed, and the same outputs from a Dask cluster."""

from __future__ import annotations

import csv
import json
from pathlib import Path

import pytest

from magcal.batch import BatchOptions, local_executor, run_batch
from magcal.cli import main
from magcal.simulate import SimulationConfig, simulate

UNITS = (("U1", "pelvis"), ("U2", "left thigh"))


def _write(recording, path: Path, unit: str, segment: str) -> None:
    recording.meta.update(unit_id=unit, segment=segment)
    path.parent.mkdir(parents=True, exist_ok=True)
    recording.save(path)


def make_study(root: Path, sessions=("S01", "S02"), refuse=("S02", "U2")) -> Path:
    """Sessions of two units (30 s calibrations at 50 Hz, one 8 s trial); the unit ``refuse``
    only rests (refused up front)."""
    for s_index, session in enumerate(sessions):
        for u_index, (unit, segment) in enumerate(UNITS):
            seed = 10 * s_index + u_index
            motion = "static" if (session, unit) == refuse else "calibration"
            rec, _ = simulate(SimulationConfig(duration_s=30.0, rate_hz=50.0, motion=motion),
                              seed=seed)
            _write(rec, root / session / "calibration" / f"{unit}.csv", unit, segment)
            trial, _ = simulate(SimulationConfig(duration_s=8.0, rate_hz=50.0,
                                                 motion="validation"), seed=seed + 100)
            _write(trial, root / session / "trials" / "walk" / f"{unit}.csv", unit, segment)
    return root


def _rows(path: Path) -> list[dict]:
    with path.open(newline="") as f:
        return list(csv.DictReader(f))


def _outputs(out: Path) -> dict[str, bytes]:
    """Every output file, with the lines that carry a creation time removed."""
    files = {}
    for path in sorted(out.rglob("*")):
        if path.is_file() and path.name != "manifest.json":
            text = path.read_bytes()
            files[path.relative_to(out).as_posix()] = b"\n".join(
                line for line in text.split(b"\n") if b"created_utc" not in line)
    return files


@pytest.fixture(scope="module")
def study(tmp_path_factory) -> Path:
    return make_study(tmp_path_factory.mktemp("study"))


def test_a_study_gives_every_output_and_lists_the_refused_unit(study, tmp_path, capsys):
    out = tmp_path / "out"
    status = main(["batch", str(study), "-o", str(out), "--jobs", "2"])
    assert status == 3  # one unit refused
    for session in ("S01", "S02"):
        profiles = out / session / "profiles"
        doc = json.loads((profiles / "set.json").read_text())
        assert doc["format"] == "magcal-profile-set"
        assert [e["unit_id"] for e in doc["profiles"]] == ["U1", "U2"]
        assert (out / session / "trials" / "walk.sto").is_file()
        assert (out / session / "trials" / "walk" / "U1.posture.csv").is_file()
    refused = [e for e in json.loads((out / "S02/profiles/set.json").read_text())["profiles"]
               if e["refused"]]
    assert [e["unit_id"] for e in refused] == ["U2"] and refused[0]["profile"] is None
    assert (out / "S01/profiles/U2.json").is_file() and not (out / "S02/profiles/U2.json").exists()

    summary = _rows(out / "summary.csv")
    assert [(r["session"], r["unit_id"], r["segment"]) for r in summary] == [
        ("S01", "U1", "pelvis"), ("S01", "U2", "left thigh"),
        ("S02", "U1", "pelvis"), ("S02", "U2", "left thigh")]
    assert [bool(r["refused"]) for r in summary] == [False, False, False, True]
    assert all(r["method"] == "kondo-2" for r in summary)

    trials = {(r["session"], r["trial"]): r for r in _rows(out / "trials.csv")}
    assert trials[("S01", "walk")]["status"] == "ok"
    assert trials[("S01", "walk")]["units"] == "2" and int(trials[("S01", "walk")]["frames"]) > 300
    assert trials[("S02", "walk")]["status"].startswith("left out (no good profile): U2")
    sto = (out / "S01/trials/walk.sto").read_text().splitlines()
    header = sto[sto.index("endheader") + 1].split("\t")
    assert header == ["time", "pelvis_imu", "femur_l_imu"]  # segment words -> OpenSim names
    manifest = json.loads((out / "manifest.json").read_text())
    assert len(manifest["tasks"]) == 6  # 4 units + 2 trials
    assert "S01/calibration/U1.csv" in manifest["tasks"]


def test_a_second_run_redoes_only_what_changed(study, tmp_path):
    out = tmp_path / "out"
    options = BatchOptions()
    with local_executor(1) as executor:
        first = run_batch(study, out, options, executor)
    before = {p: p.stat().st_mtime_ns for p in out.rglob("*") if p.name != "manifest.json"}
    assert (first.ran, first.reused) == (6, 0)
    with local_executor(1) as executor:
        again = run_batch(study, out, options, executor)
    assert (again.ran, again.reused) == (0, 6)
    after = {p: p.stat().st_mtime_ns for p in out.rglob("*") if p.name != "manifest.json"}
    changed = {p.name for p in before if before[p] != after[p]}
    assert changed <= {"summary.csv", "trials.csv"}  # rewritten with the same content
    assert (out / "summary.csv").read_text() == _summary_text(first)

    # a new calibration recording for S01/U1: that unit and S01's trial are redone, no more
    rec, _ = simulate(SimulationConfig(duration_s=30.0, rate_hz=50.0), seed=77)
    changed_study = tmp_path / "study2"
    import shutil

    shutil.copytree(study, changed_study)
    _write(rec, changed_study / "S01/calibration/U1.csv", "U1", "pelvis")
    shutil.copytree(out, tmp_path / "out2")
    with local_executor(1) as executor:
        third = run_batch(changed_study, tmp_path / "out2", options, executor)
    assert (third.ran, third.reused) == (2, 4)

    # another fusion setting redoes the trials only
    with local_executor(1) as executor:
        fourth = run_batch(study, out, BatchOptions(variant="real-time"), executor)
    assert (fourth.ran, fourth.reused) == (2, 4)


def _summary_text(result) -> str:
    from magcal.batch import SUMMARY_COLUMNS, _csv_text

    return _csv_text(SUMMARY_COLUMNS, result.units)


def test_a_deleted_output_is_made_again(study, tmp_path):
    out = tmp_path / "out"
    with local_executor(1) as executor:
        run_batch(study, out, BatchOptions(), executor)
    (out / "S01/trials/walk.sto").unlink()
    with local_executor(1) as executor:
        again = run_batch(study, out, BatchOptions(), executor)
    assert (again.ran, again.reused) == (1, 5)
    assert (out / "S01/trials/walk.sto").is_file()


def test_bad_input_is_one_line(tmp_path, capsys):
    assert main(["batch", str(tmp_path / "missing"), "-o", str(tmp_path / "o")]) == 2
    assert "does not exist" in capsys.readouterr().err
    (tmp_path / "empty").mkdir()
    assert main(["batch", str(tmp_path / "empty"), "-o", str(tmp_path / "o")]) == 2
    assert "holds no session" in capsys.readouterr().err


def test_a_dask_cluster_gives_the_same_outputs(study, tmp_path):
    distributed = pytest.importorskip("distributed")
    local_out, cluster_out = tmp_path / "local", tmp_path / "cluster"
    assert main(["batch", str(study), "-o", str(local_out), "--jobs", "1"]) == 3
    with distributed.LocalCluster(n_workers=2, threads_per_worker=1, processes=True,
                                  dashboard_address=None) as cluster:
        assert main(["batch", str(study), "-o", str(cluster_out),
                     "--scheduler", cluster.scheduler_address]) == 3
    assert _outputs(local_out) == _outputs(cluster_out)
    # S01: 2 profiles, set.json, .sto, 2 posture CSVs; S02 (U2 refused): 1, 1, 1, 1; 2 tables
    assert len(_outputs(local_out)) == 12
