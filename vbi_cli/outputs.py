"""A run's outputs as one unit: staged privately, committed together, checked by readers.

``vbi run ... --out DIR [--mcap F] [--rerun G]`` writes nothing under its
final names while it runs.  Everything goes into private folders made with
``mkdtemp`` (mode 0700, unpredictable names, so nothing planted can be
followed): ``.DIR.vbi-stage-XXXXXXXX`` beside ``DIR`` and, for a recording
outside ``DIR``, ``.F.vbi-stage-XXXXXXXX`` beside ``F``.  When every file is
complete, a marker ``complete.json`` (every file of the unit with its size
and SHA-256, the recordings with their final and staged paths, a run id and
the vbi version) is written into the staged folder, and the unit is
committed:

1. the staged folder and ``DIR`` are exchanged in one ``renameat2``
   (``RENAME_EXCHANGE``) — the commit point: before it ``DIR`` is the previous
   run's, after it the new one's, never a mixture (stale PNGs of an earlier run
   go with the old folder);
2. each recording outside ``DIR`` is renamed into place (``os.replace``);
3. the old folder is removed.

SIGINT and SIGTERM are held back during the commit and take effect after it;
before it they abandon the run and remove its temporaries, leaving ``DIR`` and
the recordings as they were.  A ``kill -9`` between steps 1 and 2 leaves the
new ``DIR`` whose marker names the staged recordings: :func:`check_outputs`
(every reader) and the next run into ``DIR`` roll the commit forward.  The
leftovers of a killed run (its private folders) are removed by the next run.

A lock (``.DIR.vbi-lock`` beside ``DIR``, and one beside each recording;
``flock``, released by the kernel when the process dies) keeps two runs from
writing one ``DIR`` or one recording.

Because ``DIR`` is replaced as a whole, an existing ``DIR`` may hold only what
a run writes (summary.json, histories.nc, complete.json, PNGs and recordings
named into it); anything else is refused before the run.
"""

from __future__ import annotations

import contextlib
import ctypes
import ctypes.util
import errno
import fcntl
import hashlib
import json
import os
import shutil
import stat
import tempfile
import uuid
from pathlib import Path

from vbi_core.errors import VbiError
from vbi_core.interrupts import signals_held as _signals_held
from vbi_core.interrupts import uninterrupted as _uninterrupted

MARKER = "complete.json"
STAGE_TAG = ".vbi-stage-"
LOCK_TAG = ".vbi-lock"
RUN_FILES = ("summary.json", "histories.nc", MARKER, "report.html")  # report.html: vbi report DIR (issue 15)
FOLDER_RECORDINGS = ("--rosbag",)

__all__ = ["OutputUnit", "check_outputs", "MARKER"]


# ------------------------------------------------------------------ atomic exchange of two paths
_RENAME_EXCHANGE = 2
_AT_FDCWD = -100
_libc = None


def _exchange(a: Path, b: Path) -> bool:
    """Swap ``a`` and ``b`` atomically (Linux renameat2); False where not supported."""
    global _libc
    if _libc is None:
        try:
            _libc = ctypes.CDLL(ctypes.util.find_library("c") or "libc.so.6", use_errno=True)
            _libc.renameat2  # noqa: B018 - glibc >= 2.28
        except (OSError, AttributeError):
            _libc = False
    if not _libc:
        return False
    rc = _libc.renameat2(_AT_FDCWD, os.fsencode(a), _AT_FDCWD, os.fsencode(b), _RENAME_EXCHANGE)
    if rc == 0:
        return True
    err = ctypes.get_errno()
    if err in (errno.EINVAL, errno.ENOSYS, errno.ENOTSUP):
        return False
    raise OSError(err, os.strerror(err), str(b))


def _sha256(path: Path) -> str:
    h = hashlib.sha256()
    with open(path, "rb") as fh:
        for chunk in iter(lambda: fh.read(1 << 20), b""):
            h.update(chunk)
    return h.hexdigest()


def _fsync_dir(path: Path) -> None:
    try:
        fd = os.open(path, os.O_RDONLY | os.O_DIRECTORY)
    except OSError:
        return
    try:
        os.fsync(fd)
    except OSError:
        pass
    finally:
        os.close(fd)


def _is_stage_name(name: str, target_name: str) -> bool:
    prefix = f".{target_name}{STAGE_TAG}"
    rest = name[len(prefix):]
    return name.startswith(prefix) and len(rest) == 8 and "." not in rest


class _Lock:
    """An exclusive ``flock`` on ``.NAME.vbi-lock`` beside ``target`` (never follows a link)."""

    def __init__(self, target: Path, what: str):
        self.path = target.parent / f".{target.name}{LOCK_TAG}"
        self.what = what
        self.fd = None

    def acquire(self) -> None:
        for _ in range(5):
            try:
                fd = os.open(self.path, os.O_RDWR | os.O_CREAT | os.O_NOFOLLOW | os.O_CLOEXEC, 0o600)
            except OSError as exc:
                raise VbiError(f"{self.what}: cannot create the lock file {self.path}: {exc.strerror}") from None
            try:
                fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
            except OSError:
                os.close(fd)
                raise VbiError(f"{self.what} is being written by another vbi run (lock {self.path}); wait for it "
                               "or choose another path") from None
            st = os.fstat(fd)
            if not stat.S_ISREG(st.st_mode):
                os.close(fd)
                raise VbiError(f"{self.what}: the lock file {self.path} is not a regular file")
            try:
                now = os.lstat(self.path)
            except FileNotFoundError:
                now = None
            if now is not None and (now.st_ino, now.st_dev) == (st.st_ino, st.st_dev):
                if st.st_uid != os.geteuid():
                    os.close(fd)
                    raise VbiError(f"{self.what}: the lock file {self.path} belongs to another user")
                self.fd = fd
                return
            os.close(fd)  # the holder removed it as we opened it: try again
        raise VbiError(f"{self.what}: cannot take the lock {self.path}")

    def release(self) -> None:
        if self.fd is not None:
            try:
                os.unlink(self.path)
            except OSError:
                pass
            os.close(self.fd)
            self.fd = None


def _nearest_existing(path: Path) -> Path:
    p = path
    while not os.path.lexists(p):
        p = p.parent
    return p


class OutputUnit:
    """The outputs of one run: ``out`` (a folder) and recordings (``{flag: path}``)."""

    def __init__(self, out: str | os.PathLike, recordings: dict[str, str | os.PathLike] | None = None,
                 inputs: tuple = (), own: tuple[str, ...] = RUN_FILES, own_suffixes: tuple[str, ...] = (".png",)):
        """``own``, ``own_suffixes``: the names the command writes into ``out`` (an
        existing ``out`` may hold only those; the marker is always one of them)."""
        self.own = tuple(own) + (MARKER,)
        self.own_suffixes = tuple(own_suffixes)
        self.flag_out = str(out)
        out = Path(os.path.abspath(out))
        if out.is_symlink():
            out = Path(os.path.realpath(out))
        self.out = out
        self.recordings = {flag: Path(os.path.abspath(p)) for flag, p in (recordings or {}).items() if p}
        #: recordings that are folders (a rosbag2 bag): exchanged whole, like --out
        self.folders = {flag for flag in self.recordings if flag in FOLDER_RECORDINGS}
        self.inputs = tuple(Path(p) for p in inputs)
        self.stage: Path | None = None
        self.staged: dict[str, Path] = {}
        self._stage_dirs: list[Path] = []
        self._locks: list[_Lock] = []
        self._made_dirs: list[Path] = []
        self.committed = False

    # ------------------------------------------------------------------ before the run
    def check(self) -> None:
        """Refuse, in one line, outputs that cannot be written — before the run."""
        out = self.out
        if os.path.lexists(out) and not out.is_dir():
            raise VbiError(f"--out {self.flag_out} exists and is not a folder")
        cwd = Path(os.path.realpath(os.getcwd()))
        if out.is_dir() and (cwd == Path(os.path.realpath(out)) or Path(os.path.realpath(out)) in cwd.parents):
            raise VbiError(f"--out {self.flag_out} is the current folder or holds it; the outputs replace --out as "
                           "a whole, so give a folder below it (e.g. --out results)")
        if out.is_dir() and os.path.ismount(out):
            raise VbiError(f"--out {self.flag_out} is a mount point; the outputs are staged beside --out and moved "
                           "in, so give a folder inside it")
        base = _nearest_existing(out.parent)
        if not base.is_dir():
            raise VbiError(f"--out {self.flag_out}: {base} is a file, not a folder")
        if not os.access(base, os.W_OK | os.X_OK):
            raise VbiError(f"--out {self.flag_out}: folder {base} is not writable (the outputs are staged beside "
                           "--out and moved into place)")
        inside = {p.name for p in self.recordings.values() if p.parent == out}
        if out.is_dir():
            if not os.access(out, os.R_OK | os.W_OK | os.X_OK):
                raise VbiError(f"--out {self.flag_out}: the folder is not writable")
            foreign = []
            for entry in sorted(os.listdir(out)):
                p = out / entry
                ours = entry in self.own or entry.endswith(self.own_suffixes) or entry in inside
                if not ours or p.is_symlink() or not p.is_file():
                    foreign.append(entry)
            if foreign:
                shown = ", ".join(foreign[:3]) + (", ..." if len(foreign) > 3 else "")
                raise VbiError(f"--out {self.flag_out} holds files that are not outputs of a vbi run ({shown}); the "
                               "folder is replaced as a whole by the new outputs, so give an empty or new folder")
        seen: dict[Path, str] = {}
        for flag, p in self.recordings.items():
            if p in seen:
                raise VbiError(f"{flag} {p} is the same file as {seen[p]}; give each recording its own file")
            seen[p] = flag
            if p == out or out in p.parents and p.parent != out:
                raise VbiError(f"{flag} {p}: a recording inside --out must be directly in it")
            if p.parent == out and (p.name in self.own or p.name.endswith(self.own_suffixes)):
                raise VbiError(f"{flag} {p} would overwrite the run's own {p.name}; give another name")
            if flag in self.folders:
                if p.parent == out or out in p.parents:
                    raise VbiError(f"{flag} {p} is inside --out; give the bag a folder of its own")
            elif p.is_dir():
                raise VbiError(f"{flag} {p} is a folder; give a file name")
            for q in self.inputs:
                if _same(p, q):
                    raise VbiError(f"{flag} {p} names an input of the run ({q}); give another file name")
            if p.parent != out:
                if not p.parent.is_dir():
                    raise VbiError(f"{flag} {p}: folder {p.parent} does not exist")
                if not os.access(p.parent, os.W_OK | os.X_OK):
                    raise VbiError(f"{flag} {p}: folder {p.parent} is not writable")

    def free_bytes(self) -> int:
        return shutil.disk_usage(_nearest_existing(self.out.parent)).free

    # ------------------------------------------------------------------ staging
    def __enter__(self) -> "OutputUnit":
        self.check()
        try:
            with _signals_held():  # nothing is created that its clean-up would not know of
                self._open()
        except BaseException:
            _uninterrupted(self._abandon)
            raise
        return self

    def _open(self) -> None:
        missing = []
        p = self.out.parent
        while not os.path.lexists(p):
            missing.append(p)
            p = p.parent
        for d in reversed(missing):
            try:
                os.mkdir(d)
            except OSError as exc:
                raise VbiError(f"--out {self.flag_out}: cannot create folder {d}: {exc.strerror}") from None
            self._made_dirs.append(d)
        targets = [("--out " + self.flag_out, self.out)] + [(f"{f} {p}", p) for f, p in self.recordings.items()
                                                             if p.parent != self.out]
        for what, target in targets:
            lock = _Lock(target, what)
            lock.acquire()
            self._locks.append(lock)
        self._recover_and_clean()
        try:
            self.stage = Path(tempfile.mkdtemp(prefix=f".{self.out.name}{STAGE_TAG}", dir=self.out.parent))
        except OSError as exc:
            raise VbiError(f"--out {self.flag_out}: cannot write beside it: {exc.strerror}") from None
        self._stage_dirs.append(self.stage)
        for flag, p in self.recordings.items():
            if p.parent == self.out:
                self.staged[flag] = self.stage / p.name
            else:
                try:
                    d = Path(tempfile.mkdtemp(prefix=f".{p.name}{STAGE_TAG}", dir=p.parent))
                except OSError as exc:
                    raise VbiError(f"{flag} {p}: cannot write beside it: {exc.strerror}") from None
                self._stage_dirs.append(d)
                self.staged[flag] = d / p.name

    def _recover_and_clean(self) -> None:
        """Roll forward a commit a kill interrupted, then remove the private folders of killed runs."""
        with contextlib.suppress(VbiError):
            _roll_forward(self.out)
        for target in [self.out, *self.recordings.values()]:
            with contextlib.suppress(OSError):
                for entry in os.listdir(target.parent):
                    if _is_stage_name(entry, target.name):
                        shutil.rmtree(target.parent / entry, ignore_errors=True)

    def __exit__(self, exc_type, exc, tb) -> None:
        _uninterrupted(self._release if self.committed else self._abandon)

    def _abandon(self) -> None:
        for d in self._stage_dirs:
            shutil.rmtree(d, ignore_errors=True)
        self._stage_dirs.clear()
        self._release()
        for d in reversed(self._made_dirs):
            with contextlib.suppress(OSError):
                os.rmdir(d)
        self._made_dirs.clear()

    def _release(self) -> None:
        for lock in reversed(self._locks):
            lock.release()
        self._locks.clear()

    # ------------------------------------------------------------------ commit
    def commit(self) -> None:
        """Move the staged unit into place (see the module docstring)."""
        stage = self.stage
        files = {}
        for entry in sorted(os.listdir(stage)):
            p = stage / entry
            if entry != MARKER and p.is_file():
                files[entry] = {"bytes": p.stat().st_size, "sha256": _sha256(p)}
                _fsync_file(p)
        recs = []
        for flag, final in self.recordings.items():
            staged = self.staged[flag]
            if not (staged.is_dir() if flag in self.folders else staged.is_file()):
                raise VbiError(f"{flag} {final}: the recording was not written")
            if final.parent == self.out:
                continue
            _fsync_file(staged)
            size, digest = _digest(staged)
            recs.append({"flag": flag, "path": str(final), "staged": str(staged), "bytes": size, "sha256": digest,
                         "folder": flag in self.folders})
        from vbi_core import __version__

        marker = {"complete": True, "run_id": uuid.uuid4().hex, "vbi_version": __version__, "files": files,
                  "recordings": recs}
        fd, tmp = tempfile.mkstemp(prefix=".complete.", dir=stage)
        with os.fdopen(fd, "w") as fh:
            json.dump(marker, fh, indent=2)
            fh.write("\n")
            fh.flush()
            os.fsync(fh.fileno())
        os.replace(tmp, stage / MARKER)
        # private while staged; in place, the modes a plain mkdir/open would give (an existing --out keeps its own)
        umask = os.umask(0)
        os.umask(umask)
        for entry in os.listdir(stage):
            os.chmod(stage / entry, 0o666 & ~umask)
        for rec in recs:
            os.chmod(rec["staged"], (0o777 if rec["folder"] else 0o666) & ~umask)
        os.chmod(stage, (self.out.stat().st_mode & 0o7777) if self.out.is_dir() else 0o777 & ~umask)
        _fsync_dir(stage)
        try:
            self._swap(stage, recs)
        except OSError as exc:
            if self.committed:  # --out is in place; a recording could not follow (its staged copy is kept)
                raise VbiError(f"--out {self.flag_out} is in place but a recording could not be moved beside it "
                               f"({exc.strerror}: {exc.filename}); reading --out completes the move") from None
            raise VbiError(f"--out {self.flag_out}: cannot move the outputs into place ({exc.strerror}); "
                           "the previous outputs are kept") from None

    def _swap(self, stage: Path, recs: list) -> None:
        with _signals_held():
            old = None
            if self.out.is_dir():
                if _exchange(stage, self.out):
                    old = stage
                else:  # no atomic exchange here: two renames (a short window without DIR)
                    old = Path(tempfile.mkdtemp(prefix=f".{self.out.name}{STAGE_TAG}", dir=self.out.parent))
                    self._stage_dirs.append(old)
                    os.rename(self.out, old)
                    try:
                        os.rename(stage, self.out)
                    except OSError:
                        os.rename(old, self.out)  # the previous outputs back in place
                        raise
            else:
                os.rename(stage, self.out)
            self._stage_dirs.remove(stage)
            if old is not None and old not in self._stage_dirs:
                self._stage_dirs.append(old)
            _fsync_dir(self.out.parent)
            self.committed = True
            for rec in recs:
                staged, final = Path(rec["staged"]), Path(rec["path"])
                _move_into_place(staged, final, rec["folder"])
                with contextlib.suppress(OSError):
                    os.rmdir(staged.parent)
                with contextlib.suppress(ValueError):
                    self._stage_dirs.remove(staged.parent)
                _fsync_dir(final.parent)
            for d in self._stage_dirs:
                shutil.rmtree(d, ignore_errors=True)
            self._stage_dirs.clear()
            self._made_dirs.clear()


def _digest(path: Path) -> tuple[int, str]:
    """Size and SHA-256 of a file, or of a folder's files (their names and digests)."""
    if not path.is_dir():
        return path.stat().st_size, _sha256(path)
    h, size = hashlib.sha256(), 0
    for p in sorted(q for q in path.rglob("*") if q.is_file()):
        size += p.stat().st_size
        h.update(f"{p.relative_to(path)}\0{_sha256(p)}\n".encode())
    return size, h.hexdigest()


def _move_into_place(staged: Path, final: Path, folder: bool) -> None:
    """A file by ``os.replace``; a folder by an atomic exchange with the old one
    (which is then removed), or a rename where there was none."""
    if not folder:
        os.replace(staged, final)
    elif os.path.isdir(final) and not os.path.islink(final):
        if not _exchange(staged, final):
            aside = Path(tempfile.mkdtemp(prefix=f".{final.name}{STAGE_TAG}", dir=final.parent))
            os.rename(final, aside / "old")
            os.rename(staged, final)
            staged = aside
        shutil.rmtree(staged, ignore_errors=True)
    else:
        os.rename(staged, final)


def _fsync_file(path: Path) -> None:
    with contextlib.suppress(OSError):
        fd = os.open(path, os.O_RDONLY)
        try:
            os.fsync(fd)
        finally:
            os.close(fd)


def _same(a: Path, b: Path) -> bool:
    try:
        return os.path.samefile(a, b)
    except OSError:
        return os.path.abspath(a) == os.path.abspath(b)


# ------------------------------------------------------------------ readers
def _read_marker(out: Path) -> dict:
    path = out / MARKER
    try:
        marker = json.loads(path.read_text())
    except FileNotFoundError:
        raise VbiError(f"{out} is not a complete vbi run: no {MARKER}") from None
    except (OSError, ValueError, UnicodeDecodeError):
        raise VbiError(f"{out} is not a complete vbi run: {MARKER} is unreadable") from None
    if not isinstance(marker, dict) or marker.get("complete") is not True:
        raise VbiError(f"{out} is not a complete vbi run: {MARKER} is malformed")
    return marker


def _roll_forward(out: Path) -> dict:
    marker = _read_marker(out)
    for rec in marker.get("recordings", ()):
        staged, final = Path(rec["staged"]), Path(rec["path"])
        if staged.exists() and _digest(staged)[1] == rec["sha256"]:
            _move_into_place(staged, final, bool(rec.get("folder")))
            with contextlib.suppress(OSError):
                os.rmdir(staged.parent)
    return marker


def check_outputs(out: str | os.PathLike) -> dict:
    """The marker of the complete run in ``out``, every file checked against it
    (size and SHA-256), recordings included; a commit a kill interrupted is
    completed first.  Raises VbiError naming what is missing or changed."""
    out = Path(out)
    lock = _Lock(Path(os.path.abspath(out)), f"--out {out}")
    held = False
    with contextlib.suppress(VbiError):
        lock.acquire()
        held = True
    try:
        marker = _roll_forward(out) if held else _read_marker(out)
    finally:
        if held:
            lock.release()
    entries = {**{name: out / name for name in marker.get("files", {})}}
    wanted = dict(marker.get("files", {}))
    for rec in marker.get("recordings", ()):
        entries[rec["path"]] = Path(rec["path"])
        wanted[rec["path"]] = rec
    for name, path in entries.items():
        want = wanted[name]
        if not (path.is_dir() if want.get("folder") else path.is_file()):
            raise VbiError(f"{out} is not a complete vbi run: {path} is missing")
        if _digest(path) != (want["bytes"], want["sha256"]):
            raise VbiError(f"{out} is not a complete vbi run: {path} is not the file this run wrote")
    return marker
