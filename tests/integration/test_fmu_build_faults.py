"""Faults during ``vbi fmu build``: kill -9, SIGINT and SIGTERM at random points (20
each) leave at ``--out`` either the previous complete FMU or the new complete one —
never a truncated or mixed file — and SIGINT / SIGTERM leave no temporaries."""

from __future__ import annotations

import random
import signal
import subprocess
import time
import zipfile
from pathlib import Path

import pytest

N_PER_SIGNAL = 20
SCENARIOS = ("vbi2d-sprung-mass", "fryba-moving-force")  # alternated, so a new FMU differs from the previous


def _model_of(path: Path) -> str:
    """The scenario the FMU at ``path`` was built from; fails on anything but a whole FMU."""
    with zipfile.ZipFile(path) as z:
        assert z.testzip() is None, f"{path}: a damaged member"
        names = z.namelist()
        assert "modelDescription.xml" in names and any(n.startswith("binaries/") for n in names), names
        text = z.read("modelDescription.xml").decode()
    hits = [s for s in SCENARIOS if s.replace("-", "_") in text or s in text]
    assert len(hits) == 1, "the model description names neither scenario"
    return hits[0]


@pytest.mark.requires("pythonfmu")
def test_faults_leave_the_previous_or_the_new_complete_fmu(tmp_path, python, repo_env):
    out = tmp_path / "m.fmu"
    env = repo_env(OMP_NUM_THREADS="1")

    def build(k: int) -> subprocess.Popen:
        return subprocess.Popen([python, "-m", "vbi_cli.main", "fmu", "build", SCENARIOS[k % 2], "--out", str(out)],
                                env=env, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True)

    typical_s = 0.0
    for k in (1, 0):  # one whole build of each scenario: the slower one sets the window the faults span
        t0 = time.perf_counter()
        whole = build(k)
        assert whole.wait(120) == 0, whole.stderr.read()
        typical_s = max(typical_s, time.perf_counter() - t0)
    assert _model_of(out) == SCENARIOS[0]
    rng = random.Random(20261216)
    outcomes = {"previous": 0, "new": 0}
    after_kills: set[str] = set()  # what a kill -9 may leave (it cannot clean up)
    k = 1
    for sig in (signal.SIGKILL, signal.SIGINT, signal.SIGTERM):
        for _ in range(N_PER_SIGNAL):
            before = _model_of(out)
            proc = build(k)
            time.sleep(rng.uniform(0.0, 1.6 * typical_s))  # the file is replaced near the end of a build
            proc.send_signal(sig)
            code = proc.wait(120)
            after = _model_of(out)  # a whole FMU, whichever it is
            if after == before:
                outcomes["previous"] += 1
            else:
                assert after == SCENARIOS[k % 2]
                outcomes["new"] += 1
                k += 1  # the next build must differ from this one
            others = {p.name for p in tmp_path.iterdir() if p.name != out.name}
            if sig == signal.SIGKILL:
                after_kills |= others
            else:
                assert code in (0, 130, 143, -2, -15), (sig, code, proc.stderr.read())
                assert others <= after_kills, f"{sig.name} left temporaries: {sorted(others - after_kills)}"
    # the random delays span the build: some faults hit before the file is replaced, some after
    assert outcomes["previous"] >= 5 and outcomes["new"] >= 3, outcomes


def test_an_interrupt_that_breaks_a_clean_up_is_still_an_interrupt(monkeypatch, tmp_path, capsys):
    # a build interrupted inside a `with` whose exit then fails (a file closed under it: EBADF, seen once in this
    # test's neighbour above) must end as an interrupt (exit 130, "no partial output"), not as "cannot write"
    # (exit 2, a problem the user could fix); the same error without an interrupt behind it stays the user's
    import errno

    from fmu import cli
    from vbi_cli.main import main

    def interrupted_build(*args, **kwargs):
        try:
            raise KeyboardInterrupt
        except KeyboardInterrupt:
            raise OSError(errno.EBADF, "Bad file descriptor") from None

    def failing_build(*args, **kwargs):
        raise OSError(errno.ENOSPC, "No space left on device")

    argv = ["fmu", "build", "train-simple-span", "--out", str(tmp_path / "m.fmu")]
    monkeypatch.setattr(cli, "build_bridge_fmu", interrupted_build)
    assert main(argv) == 130
    assert "interrupted" in capsys.readouterr().err
    monkeypatch.setattr(cli, "build_bridge_fmu", failing_build)
    assert main(argv) == 2
    assert "cannot write" in capsys.readouterr().err


@pytest.mark.requires("pythonfmu")
def test_a_signal_just_after_the_temporary_is_made_leaves_no_temporary(monkeypatch, tmp_path, capsys):
    # the window the random faults above hit once in a while: SIGTERM right as the FMU's temporary is created,
    # before the code that removes it is reached; with the signals held there, the build ends as terminated
    # (143) and leaves nothing but what was there
    import os
    import tempfile

    from vbi_cli.main import main

    real = tempfile.mkstemp

    def mkstemp_then_signal(*args, **kwargs):
        made = real(*args, **kwargs)
        if str(kwargs.get("prefix", "")).startswith(".m.fmu."):
            os.kill(os.getpid(), signal.SIGTERM)
        return made

    monkeypatch.setattr(tempfile, "mkstemp", mkstemp_then_signal)
    assert main(["fmu", "build", SCENARIOS[0], "--out", str(tmp_path / "m.fmu")]) == 143
    assert "terminated" in capsys.readouterr().err
    assert sorted(p.name for p in tmp_path.iterdir()) == []
