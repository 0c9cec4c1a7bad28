"""Every writing command against an unwritable folder, a read-only file and a full disk
(CONTRACTS.md 4): exit 2 with one line, found before computing, nothing half-written."""

from __future__ import annotations

import errno
import os
import stat
import subprocess

import pytest

import magcal.outputs
from magcal.cli import main
from magcal.outputs import write_atomic
from magcal.simulate import SimulationConfig, simulate


@pytest.fixture(scope="module")
def inputs(tmp_path_factory):
    folder = tmp_path_factory.mktemp("inputs")
    recording, _ = simulate(SimulationConfig(duration_s=30.0, motion="validation"), seed=4)
    recording.save(folder / "rec.csv")
    profile = folder / "p.json"
    assert main(["calibrate", str(folder / "rec.csv"), "--method", "ellipsoid", "-o",
                 str(profile), "--accept-poor"]) == 0
    return folder


def commands(inputs, out):
    """Every command that writes a file, writing to ``out``."""
    rec, profile = str(inputs / "rec.csv"), str(inputs / "p.json")
    return {
        "simulate": ["simulate", out, "--duration", "5"],
        "simulate --truth": ["simulate", str(inputs / "never.csv"), "--duration", "5",
                             "--truth", out],
        "calibrate": ["calibrate", rec, "--method", "ellipsoid", "-o", out, "--accept-poor"],
        "apply": ["apply", profile, rec, "-o", out],
        "posture": ["posture", rec, "-o", out],
        "posture opensense": ["posture", rec, "--format", "opensense", "-o", out],
    }


COMMANDS = ("simulate", "simulate --truth", "calibrate", "apply", "posture",
            "posture opensense")


@pytest.fixture
def no_computing(monkeypatch):
    """Fail loudly if a command computes before it checked its output."""
    def refuse(*_a, **_k):
        raise AssertionError("computed before checking the output path")

    import magcal.cli.lab
    import magcal.cli.posture
    import magcal.posture
    import magcal.session
    import magcal.simulate
    monkeypatch.setattr(magcal.session.Session, "run", refuse)
    monkeypatch.setattr(magcal.simulate.Simulator, "recording", refuse)
    for module in (magcal.posture, magcal.cli.posture, magcal.cli.lab):  # bound by import
        if hasattr(module, "fuse_vqf"):
            monkeypatch.setattr(module, "fuse_vqf", refuse)


def _one_line_exit_2(argv, capsys) -> str:
    assert main(argv) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "Traceback" not in err, err
    return err


def _no_leftovers(folder):
    assert not [p.name for p in folder.iterdir() if p.name.endswith(".tmp")]


@pytest.mark.parametrize("name", COMMANDS)
def test_missing_folder(name, inputs, tmp_path, capsys, no_computing):
    out = tmp_path / "no-such-folder" / "out.csv"
    err = _one_line_exit_2(commands(inputs, str(out))[name], capsys)
    assert "does not exist" in err and not out.parent.exists()


@pytest.mark.parametrize("name", COMMANDS)
def test_existing_read_only_file(name, inputs, tmp_path, capsys, no_computing):
    out = tmp_path / "out.csv"
    out.write_text("keep me\n")
    out.chmod(0o444)
    err = _one_line_exit_2(commands(inputs, str(out))[name], capsys)
    assert "read-only" in err and out.read_text() == "keep me\n"
    assert not (inputs / "never.csv").exists()


@pytest.fixture
def mounted(tmp_path):
    """Mount a tmpfs with the given options (root only, as in CI); None where not allowed."""
    mounts = []

    def mount(options: str):
        point = tmp_path / f"mnt{len(mounts)}"
        point.mkdir()
        done = subprocess.run(["mount", "-t", "tmpfs", "-o", options, "tmpfs", str(point)],
                              capture_output=True)
        if done.returncode != 0:
            return None
        mounts.append(point)
        return point

    yield mount
    for point in mounts:
        subprocess.run(["umount", str(point)], capture_output=True)


@pytest.mark.parametrize("name", COMMANDS)
def test_read_only_folder(name, inputs, tmp_path, capsys, mounted, no_computing):
    folder = mounted("ro,size=64k")
    if folder is None:  # not root: permissions deny the write instead
        if os.geteuid() == 0:
            pytest.fail("root could not mount a tmpfs")
        folder = tmp_path / "locked"
        folder.mkdir(mode=0o555)
    out = folder / "out.csv"
    err = _one_line_exit_2(commands(inputs, str(out))[name], capsys)
    assert "read-only" in err or "permission" in err
    assert not out.exists()


@pytest.mark.parametrize("name", COMMANDS)
def test_full_disk(name, inputs, tmp_path, capsys, mounted, monkeypatch):
    folder = mounted("size=4k")
    if folder is not None:  # fill it: an empty file can still be created, data cannot
        fd = os.open(folder / "filler", os.O_CREAT | os.O_WRONLY)
        try:
            while os.write(fd, b"\0" * 4096):
                pass
        except OSError:
            pass
        finally:
            os.close(fd)
    else:  # not allowed to mount: the write itself reports a full disk
        def full(*_a, **_k):
            raise OSError(errno.ENOSPC, "No space left on device")

        monkeypatch.setattr(magcal.outputs, "_write_temporary", full)
        folder = tmp_path
    out = folder / "out.csv"
    err = _one_line_exit_2(commands(inputs, str(out))[name], capsys)
    assert "disk is full" in err and not out.exists()
    assert not (inputs / "never.csv").exists()  # simulate writes both files or neither
    _no_leftovers(folder)


def test_profile_set_folder_checked_before_computing(inputs, tmp_path, capsys, no_computing):
    rec = str(inputs / "rec.csv")
    err = _one_line_exit_2(["calibrate", rec, rec, "--method", "2", "-o",
                            str(tmp_path / "a" / "b")], capsys)
    assert "does not exist" in err


def test_files_get_the_users_permissions(tmp_path):
    old = os.umask(0o022)
    try:
        path = write_atomic(tmp_path / "x.json", "{}\n")
    finally:
        os.umask(old)
    assert stat.S_IMODE(path.stat().st_mode) == 0o644
    _no_leftovers(tmp_path)
