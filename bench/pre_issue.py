"""The campaign yardstick of issue 11: ``montecarlo-paper-2014`` crossings per core-minute as the code
before the issue ran them (commit PRE_ISSUE, its worker's ``run_crossing``), measured in the same
``make bench`` as today's code, in turn with it, so that the host's drift (up to 1.5x between
minutes on a shared machine) falls on both.

The old tree is taken with ``git archive`` into a temporary folder (mkdtemp) and removed after;
the campaign file it lacks (the issue added it) is copied in. It runs in a process of its own
with its own kernel build and mode cache inside that folder, on this interpreter and its packages.
Where the history lacks the commit (a shallow clone) or git is missing, :func:`OldTree` says why
and the bench goes on without the ratio."""

from __future__ import annotations

import os
import shutil
import subprocess
import sys
import tarfile
import tempfile
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
#: the last commit before issue 11 ("Crossings at the speed of the core")
PRE_ISSUE = "7591b6b"
CAMPAIGN = "montecarlo-paper-2014"

_RUN = r"""
import os, sys, time
sys.path.insert(0, os.getcwd())
os.sched_setaffinity(0, {int(sys.argv[2])})
from campaigns import load_campaign
from campaigns.crossing import run_crossing
from campaigns.indices import limits_for
from campaigns.run import make_task
from vbi_core import ckernel
assert ckernel.load() is not None, "the pre-issue kernel did not build"  # else it runs its numpy path
spec = load_campaign(%(campaign)r)
n = int(sys.argv[1])
tasks = [make_task(spec, c, limits_for(spec.user_limits)) for c in spec.crossings(n + 1)]
assert run_crossing(tasks[0])["row"]["status"] == "ok"  # the bridge, contact table and kernel once, untimed
t0 = time.process_time()
for t in tasks[1:]:
    assert run_crossing(t)["row"]["status"] == "ok"
print(60.0 * n / (time.process_time() - t0))
"""


class OldTree:
    """The pre-issue tree in a temporary folder, for ``with``; ``error``: why there is none (else None)."""

    def __init__(self, commit: str = PRE_ISSUE):
        self.commit, self.path, self.error, self._built = commit, None, None, False

    def __enter__(self) -> "OldTree":
        tmp = Path(tempfile.mkdtemp(prefix="vbi-pre-issue-"))
        try:
            archive = subprocess.run(["git", "-C", str(ROOT), "archive", "--format=tar", self.commit],
                                     capture_output=True, timeout=120)
        except (OSError, subprocess.TimeoutExpired) as exc:
            self.error = f"git archive {self.commit}: {exc}"
            shutil.rmtree(tmp, ignore_errors=True)
            return self
        if archive.returncode != 0:
            self.error = f"git archive {self.commit}: {archive.stderr.decode(errors='replace').strip()}"
            shutil.rmtree(tmp, ignore_errors=True)
            return self
        tar_path = tmp / "tree.tar"
        tar_path.write_bytes(archive.stdout)
        tree = tmp / "tree"
        with tarfile.open(tar_path) as tar:
            # our own history's files; where tarfile has extraction filters (3.11.4 on), no links out of the folder
            if hasattr(tarfile, "data_filter"):
                tar.extractall(tree, filter="data")
            else:
                tar.extractall(tree)
        tar_path.unlink()
        shutil.copy(ROOT / "campaigns" / "builtin" / f"{CAMPAIGN}.toml", tree / "campaigns" / "builtin")
        self.path = tree
        self._tmp = tmp
        return self

    def __exit__(self, *exc) -> None:
        if self.path is not None:
            shutil.rmtree(self._tmp, ignore_errors=True)

    def crossings_per_core_minute(self, n: int = 6, cpu: int = 0) -> float:
        """CPU-time throughput of ``n`` crossings run one by one by the old worker, after one untimed."""
        env = dict(os.environ, VBI_CACHE_DIR=str(self.path / ".cache"), OPENBLAS_NUM_THREADS="1",
                   OMP_NUM_THREADS="1", PYTHONPATH=str(self.path))
        if not self._built:  # that code's kernel was built by its make, not on first use
            subprocess.run([sys.executable, "-m", "vbi_core.ckernel"], cwd=self.path, env=env, capture_output=True,
                           timeout=300, check=False)
            self._built = True
        out = subprocess.run([sys.executable, "-c", _RUN % {"campaign": CAMPAIGN}, str(n), str(cpu)],
                             cwd=self.path, env=env, capture_output=True, text=True, timeout=900)
        if out.returncode != 0:
            raise RuntimeError(f"the pre-issue campaign run failed: {out.stderr.strip().splitlines()[-1:]}")
        return float(out.stdout.strip().splitlines()[-1])
