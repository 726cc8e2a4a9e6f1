"""Building the FMUs with pythonfmu (FMI 2.0) or pythonfmu3 (FMI 3.0).

An FMU's ``resources/`` folder holds:

- ``vbi_<kind>_fmi<version>_<digest>.py``: the slave script (``slave_fmi2.py`` or
  ``slave_fmi3.py``), named by the digest of everything bundled, so two FMUs of
  different builds never share a module in one host process;
- ``vbi_slave_base_<digest>.py``: ``slave_base.py``, what both slaves share; the
  script imports it by the digest at the end of its own module name;
- ``_vbi_<digest>/``: the private package, a plain copy of the ``vbi_core`` package
  (``_vbi_<digest>/vbi_core/``) and of ``fmu/engine.py`` (``_vbi_<digest>/engine.py``).
  ``vbi_core`` imports only relatively, and the engine imports ``.vbi_core`` when
  it is inside a package ``_vbi_*``, so nothing is rewritten; a ``vbi_core`` that
  the host has already imported (a different version, say) never shadows the FMU's
  solver;
- ``vbi_fmu.json``: the manifest (variables, units, descriptions, start values);
- ``scenario/scenario.toml`` and ``scenario/files/*``: the scenario, rewritten as
  a normalised TOML whose file references (a modes file, wheel/rail profiles, a
  measured irregularity) point at copies inside the FMU;
- ``pythonfmu/`` (or ``pythonfmu3/``), added by pythonfmu.

numpy and scipy are not bundled: the host's Python must have them.
"""

from __future__ import annotations

import ast
import hashlib
import json
import os
import shutil
import sys
import tempfile
from pathlib import Path

from vbi_core import ckernel
from vbi_core.contract import CapabilityError
from vbi_core.errors import ScenarioError, VbiError
from vbi_core.interrupts import signals_held, uninterrupted

HERE = Path(__file__).resolve().parent
ENGINE = HERE / "engine.py"
SLAVES = {"2": HERE / "slave_fmi2.py", "3": HERE / "slave_fmi3.py"}
SLAVE_BASE = HERE / "slave_base.py"
MANIFEST = "vbi_fmu.json"
DEFAULT_STEP_S = 0.01

__all__ = ["build_bridge_fmu", "build_irregularity_fmu", "FmuBuildError", "bundle_scenario"]


class FmuBuildError(VbiError):
    """The FMU cannot be built (missing builder package, unusable scenario, bad output path)."""


# ---------------------------------------------------------------------------- vendoring
def _core_dir() -> Path:
    import vbi_core

    return Path(vbi_core.__file__).resolve().parent


def _core_files(core: Path) -> list[Path]:
    out = []
    for p in sorted(core.rglob("*")):
        rel = p.relative_to(core)
        if p.is_dir() or "__pycache__" in rel.parts or p.suffix in (".pyc", ".pyo") or p.name.startswith("."):
            continue
        if p.name.endswith(".partial") or p.name.startswith("tmp") or p.suffix == ".so":
            continue
        out.append(p)
    return out


def source_digest() -> str:
    """Digest of everything an FMU bundles from this project (10 hex digits)."""
    h = hashlib.sha256()
    core = _core_dir()
    for p in _core_files(core):
        h.update(str(p.relative_to(core)).encode() + b"\0" + p.read_bytes() + b"\0")
    for p in (ENGINE, SLAVE_BASE, *SLAVES.values()):
        h.update(p.name.encode() + b"\0" + p.read_bytes() + b"\0")
    return h.hexdigest()[:10]


def _absolute_core_refs(source: str, where: str) -> list[str]:
    """The places of ``source`` that name the package ``vbi_core`` absolutely: an
    ``import vbi_core...`` / ``from vbi_core... import``, or a call given the string
    ``"vbi_core..."`` (``resources.files("vbi_core")``, ``import_module(...)``).
    Bundled, they would reach the host's ``vbi_core`` instead of the FMU's copy."""
    out = []
    for node in ast.walk(ast.parse(source, where)):
        if isinstance(node, ast.Import):
            names = [a.name for a in node.names]
        elif isinstance(node, ast.ImportFrom):
            names = [node.module or ""] if node.level == 0 else []
        elif isinstance(node, ast.Call):
            names = [a.value for a in node.args if isinstance(a, ast.Constant) and isinstance(a.value, str)]
        else:
            continue
        if any(n == "vbi_core" or n.startswith("vbi_core.") for n in names):
            out.append(f"{where}:{node.lineno}")
    return out


def vendor(dest: Path, package: str) -> Path:
    """Write the private package ``dest/<package>``: plain copies of vbi_core and the engine."""
    core = _core_dir()
    absolute = [ref for p in _core_files(core) if p.suffix == ".py"
                for ref in _absolute_core_refs(p.read_text(encoding="utf-8"), str(p))]
    if absolute:
        raise FmuBuildError("vbi_core must import itself relatively to be bundled into an FMU; absolute "
                            f"references to vbi_core at {', '.join(absolute)}")
    root = dest / package
    root.mkdir(parents=True)
    (root / "__init__.py").write_text(
        '"""Private copy of vbi_core and the FMU engine, bundled into an FMU (see fmu/build.py)."""\n')
    for p in _core_files(core):
        target = root / "vbi_core" / p.relative_to(core)
        target.parent.mkdir(parents=True, exist_ok=True)
        shutil.copy2(p, target)
    shutil.copy2(ENGINE, root / "engine.py")
    # the step kernel, portable: the baseline of the platform and its faster variants,
    # and the helper that asks the CPU which of them it runs (vbi_core.ckernel)
    for lib in ckernel.build_all(verbose=False).values():
        shutil.copyfile(lib, root / "vbi_core" / lib.name)
    return root


# ---------------------------------------------------------------------------- scenario
def check_referenced_files(sc, allow_outside: bool = False) -> list[tuple[str, Path]]:
    """``(key, resolved path)`` of the files the scenario's model reads; a file that
    lies (after resolving links) outside the scenario's folder is refused with one
    line unless ``allow_outside``: a scenario received from someone must not carry
    the builder's other files out in the FMU."""
    source = Path(sc.source) if getattr(sc, "source", None) else None
    folder = source.resolve().parent if source is not None and source.is_file() else None
    out = []
    for key, path in sc.referenced_files():
        ref = Path(path).resolve()
        if not ref.is_file():
            raise FmuBuildError(f"{key} = {path}: not a readable file")
        if not allow_outside and (folder is None or not ref.is_relative_to(folder)):
            link = f" (a link to {ref})" if Path(path).absolute() != ref else ""
            raise FmuBuildError(f"{key} = {path}{link} lies outside the scenario's folder"
                                f"{f' {folder}' if folder else ''}; pass --allow-outside-files to pack it into the FMU")
        out.append((key, ref))
    return out


def bundle_scenario(sc, dest: Path, *, allow_outside: bool = False) -> Path:
    """Write ``sc`` as ``dest/scenario.toml`` with the files its model reads
    (``Scenario.referenced_files``, links resolved, see ``check_referenced_files``)
    copied to ``dest/files``; nothing of the builder's machine (absolute paths)
    enters the bundle."""
    from vbi_core import toml_writer

    dest.mkdir(parents=True)
    names: dict[Path, str] = {}
    packed: dict[str, Path] = {}
    for key, ref in check_referenced_files(sc, allow_outside):
        if ref not in names:
            stem, n = ref.name, 1
            while stem in names.values():
                n += 1
                stem = f"{n}-{ref.name}"
            names[ref] = stem
            (dest / "files").mkdir(exist_ok=True)
            shutil.copyfile(ref, dest / "files" / stem)
        packed[key] = Path("files") / names[ref]
    bundled = sc
    if "bridge.file" in packed:
        bundled = bundled.replace(bridge=bundled.bridge.replace(file=packed["bridge.file"]))
    if "contact.wheel_file" in packed:
        bundled = bundled.replace(contact=bundled.contact.replace(wheel_file=packed["contact.wheel_file"],
                                                                  rail_file=packed["contact.rail_file"]))
    if "irregularity.file" in packed:
        bundled = bundled.replace(irregularity=bundled.irregularity.replace(file=packed["irregularity.file"]))
    path = dest / "scenario.toml"
    path.write_text(f"# scenario '{sc.name}' ({Path(sc.source).name}), bundled by vbi fmu build\n"
                    + toml_writer.dumps(bundled.to_dict()), encoding="utf-8")
    return path


# ---------------------------------------------------------------------------- pythonfmu
def _pythonfmu_builder(fmi_version: str):
    try:
        if fmi_version == "2":
            from pythonfmu.builder import FmuBuilder
        else:
            from pythonfmu3.builder import FmuBuilder
    except ImportError as exc:
        pkg = "pythonfmu" if fmi_version == "2" else "pythonfmu3"
        raise FmuBuildError(f"building an FMI {fmi_version}.0 FMU needs the '{pkg}' package ({exc}); "
                            f"pip install {pkg}") from None
    return FmuBuilder


def _run_builder(fmi_version: str, stage: Path, script: Path, project_files: list[Path], out: Path) -> Path:
    FmuBuilder = _pythonfmu_builder(fmi_version)
    options = {"canGetAndSetFMUstate": True, "canSerializeFMUstate": True} if fmi_version == "2" else {
        "canGetAndSetFMUState": True, "canSerializeFMUState": True, "canHandleVariableCommunicationStepSize": True}
    saved_path = list(sys.path)
    saved_modules = set(sys.modules)
    build_dir = Path(tempfile.mkdtemp(prefix="vbi-fmu-out-"))
    try:
        if fmi_version == "2":
            made = FmuBuilder.build_FMU(script, dest=build_dir / "model.fmu", project_files=project_files, **options)
        else:
            made = FmuBuilder.build_FMU(script, dest=build_dir, project_files=project_files, **options)
        made = _add_guard(Path(made), build_dir, fmi_version)
        out.parent.mkdir(parents=True, exist_ok=True)
        # a private temporary beside the target (no name to plant a link at), moved into place when complete;
        # created and removed with SIGINT/SIGTERM held, so that no interrupt falls between its creation and the
        # clean-up that knows of it (an interrupt while it is copied abandons it)
        tmp = None
        try:
            with signals_held():  # a signal noted here is raised on leaving, inside the try: tmp is known
                fd, tmp = tempfile.mkstemp(prefix=f".{out.name}.", suffix=".partial", dir=out.parent)
            with os.fdopen(fd, "wb") as dst, open(made, "rb") as src:
                shutil.copyfileobj(src, dst)
            os.chmod(tmp, 0o644)
            os.replace(tmp, out)
        finally:
            if tmp is not None:
                uninterrupted(lambda: Path(tmp).unlink(missing_ok=True))
    finally:
        # the builders import the script (and leave its folder on sys.path): undo that
        sys.path[:] = saved_path
        for name in set(sys.modules) - saved_modules:
            if name == script.stem or name.startswith(("_vbi_", "vbi_slave_base_")):
                del sys.modules[name]
        shutil.rmtree(build_dir, ignore_errors=True)
    return out


GUARD_SOURCES = {"2": HERE / "guard" / "fmi2_guard.c", "3": HERE / "guard" / "fmi3_guard.c"}
_LINUX_BINARIES = {"2": "binaries/linux64/", "3": "binaries/x86_64-linux/"}
_CAUSALITY = {"parameter": "p", "calculatedParameter": "p", "input": "i", "output": "o"}
_TYPE_LETTER = {"Real": "R", "Integer": "I", "Float64": "R", "Int32": "I", "Boolean": "B", "String": "S"}


def vr_table(model_description: bytes, fmi_version: str = "2") -> str:
    """``resources/vbi_vr.txt`` of a model description (our own, just built): one line
    ``VR TYPE CAUSALITY`` per variable, read by the guard (``fmu/guard/fmi<v>_guard.c``)."""
    import xml.etree.ElementTree as ET

    from .slave_base import FAULT_VARIABLE

    lines = ["vbi-vr 1"]
    root = ET.fromstring(model_description)
    if fmi_version == "2":
        found = [(sv, next(ch.tag for ch in sv if ch.tag in _TYPE_LETTER)) for sv in root.iter("ScalarVariable")]
    else:
        found = [(var, var.tag) for var in root.find("ModelVariables")]
    for var, kind in found:
        if kind not in _TYPE_LETTER:
            raise FmuBuildError(f"the model description has a {kind} variable the guard cannot check")
        # f: the fault flag (a local Integer the guard reads after calls pythonfmu answers OK)
        causality = "f" if var.get("name") == FAULT_VARIABLE else _CAUSALITY.get(var.get("causality", "local"), "l")
        lines.append(f"{int(var.get('valueReference'))} {_TYPE_LETTER[kind]} {causality}")
    return "\n".join(lines) + "\n"


def _elf_symbol_offset(data: bytes, name: bytes) -> int | None:
    """File offset of the code of the dynamic symbol ``name`` of an x86-64 ELF
    shared library, or None (another format, or no such symbol)."""
    import struct

    if data[:4] != b"\x7fELF" or data[4] != 2 or data[5] != 1 or struct.unpack_from("<H", data, 18)[0] != 62:
        return None
    shoff, = struct.unpack_from("<Q", data, 0x28)
    shentsize, shnum = struct.unpack_from("<HH", data, 0x3A)
    sections = [struct.unpack_from("<IIQQQQIIQQ", data, shoff + k * shentsize) for k in range(shnum)]
    for sh in sections:
        if sh[1] != 11:  # SHT_DYNSYM
            continue
        strtab = sections[sh[6]]
        for k in range(sh[5] // 24):
            st_name, _, _, shndx, value, _ = struct.unpack_from("<IBBHQQ", data, sh[4] + 24 * k)
            end = data.index(b"\0", strtab[4] + st_name)
            if data[strtab[4] + st_name:end] == name and 0 < shndx < shnum:
                sec = sections[shndx]
                return value - sec[3] + sec[4]
    return None


def _patch_pythonfmu_exit(data: bytes) -> bytes:
    """pythonfmu's library (pythonfmu 0.7.0, pythonfmu3 0.3.4) with its ELF destructor
    ``finalizePythonInterpreter`` made a no-op.

    That destructor resets the library's global ``std::shared_ptr<PyState>``, which
    the C++ static destructor of the same global has already released at ``exit()``:
    an atomic decrement (and, when it reads 1, a virtual call) on freed memory, seen
    by valgrind memcheck as "Invalid read of size 4 ... inside a block of size 128
    free'd ... by __run_exit_handlers" in every lifecycle; when the block has been
    reused by then it corrupts another object (the cause found for the intermittent
    glibc heap-corruption aborts at exit of issue 13).  With the
    destructor a no-op the static destructor releases the state exactly once.  The
    code is patched only where it is the one expected (``push`` after an optional
    ``endbr64``)."""
    at = _elf_symbol_offset(data, b"finalizePythonInterpreter")
    if at is None:
        return data
    if data[at:at + 4] == b"\xf3\x0f\x1e\xfa":  # endbr64 stays: it may be an indirect-branch target
        at += 4
    if data[at] not in (0x53, 0x55):  # push %rbx / push %rbp
        return data
    return data[:at] + b"\xc3" + data[at + 1:]  # ret


def _add_guard(fmu: Path, work: Path, fmi_version: str) -> Path:
    """The FMU with the guard in front of pythonfmu's Linux library: ``binaries/<linux>/<id>.so``
    becomes the guard (``fmu/guard/fmi<v>_guard.c``, compiled here for the platform's
    baseline), pythonfmu's library, its exit destructor patched (``_patch_pythonfmu_exit``),
    becomes ``<id>_pythonfmu.so`` beside it, and ``resources/vbi_vr.txt`` the guard's table."""
    import platform
    import zipfile

    if sys.platform != "linux" or platform.machine().lower() not in ("x86_64", "amd64"):
        # the guard sits beside pythonfmu's Linux x86-64 library and is compiled here
        print(f"vbi fmu build: warning: the FMU's guard library is built on Linux x86-64 only; this FMU "
              f"({sys.platform} {platform.machine()}) has pythonfmu's library unguarded", file=sys.stderr)
        return fmu
    cc = ckernel._compiler()
    if cc is None:
        raise FmuBuildError("building an FMU needs a C compiler (cc/gcc) for its guard library; set CC or install gcc")
    with zipfile.ZipFile(fmu) as zin:
        names = zin.namelist()
        md = zin.read("modelDescription.xml")
        prefix = _LINUX_BINARIES[fmi_version]
        libs = [n for n in names if n.startswith(prefix) and n.endswith(".so")]
        if len(libs) != 1:
            raise FmuBuildError(f"pythonfmu's FMU has {len(libs)} Linux libraries, expected one")
        guard = work / "guard.so"
        try:
            ckernel.compile_library(cc, GUARD_SOURCES[fmi_version], guard, ["-fvisibility=hidden", "-ldl"])
        except Exception as exc:  # noqa: BLE001 - subprocess.CalledProcessError and OSError
            raise FmuBuildError(f"compiling the FMU's guard library failed: {getattr(exc, 'stderr', exc)}") from None
        table = vr_table(md, fmi_version)
        out = work / "guarded.fmu"
        with zipfile.ZipFile(out, "w", zipfile.ZIP_DEFLATED) as zout:
            for info in zin.infolist():
                data = zin.read(info)
                if info.filename == libs[0]:
                    zout.writestr(libs[0][:-3] + "_pythonfmu.so", _patch_pythonfmu_exit(data))
                    zout.write(guard, libs[0])
                else:
                    zout.writestr(info, data)
            zout.writestr("resources/vbi_vr.txt", table)
    return out


def _check_out(out) -> Path:
    out = Path(out)
    if out.suffix != ".fmu":
        raise FmuBuildError(f"--out {out}: the file name must end in .fmu")
    if out.exists() and out.is_dir():
        raise FmuBuildError(f"--out {out} is a folder; give the path of the .fmu file")
    return out


def _check_version(fmi_version) -> str:
    v = str(fmi_version)
    if v not in SLAVES:
        raise FmuBuildError(f"FMI version {fmi_version!r}: 2 or 3")
    return v


def _build(kind: str, fmi_version: str, out: Path, manifest: dict, extra) -> Path:
    digest = source_digest()
    package = f"_vbi_{digest}"
    stage = Path(tempfile.mkdtemp(prefix="vbi-fmu-stage-"))
    try:
        vendor(stage, package)
        files = [stage / package]
        extra(stage, files)
        manifest = dict(manifest, kind=kind, package=package, fmi_version=fmi_version, digest=digest)
        (stage / MANIFEST).write_text(json.dumps(manifest, indent=1), encoding="utf-8")
        files.append(stage / MANIFEST)
        shutil.copyfile(SLAVE_BASE, stage / f"vbi_slave_base_{digest}.py")
        files.append(stage / f"vbi_slave_base_{digest}.py")
        script = stage / f"vbi_{kind}_fmi{fmi_version}_{digest}.py"
        shutil.copyfile(SLAVES[fmi_version], script)
        return _run_builder(fmi_version, stage, script, files, out)
    finally:
        shutil.rmtree(stage, ignore_errors=True)


def _units(interface: dict) -> dict:
    from .engine import UNITS

    used = sorted({v["unit"] for v in interface["variables"] if v.get("unit")} | {"s"})  # s: FMI 3 time
    return {u: UNITS[u] for u in used}


def prepare_for_fmu(sc, purpose: str = "the FMU"):
    """The stepper of ``sc`` with an external irregularity, as every bridge FMU runs it;
    ``vbi_core.model.prepare``'s refusals (``CapabilityError``, ``ScenarioError``) pass."""
    from vbi_core.model import prepare

    from .engine import FMU_NEEDS

    need = {"external_irregularity": True, "needs": FMU_NEEDS, "purpose": purpose}
    try:
        return prepare(sc, **need)
    except CapabilityError:
        raise
    except ScenarioError:
        if sc.duration_s is not None:
            raise
        # a train at rest and no run.duration_s: the FMU's host decides the length
        return prepare(sc.replace(run=sc.run.replace(duration_s=10.0)), **need)


# ---------------------------------------------------------------------------- public
def build_bridge_fmu(scenario, out, *, fmi_version="2", allow_outside_files=False) -> Path:
    """Build the co-simulation FMU of a scenario (built-in name or TOML file).

    Returns the path of the written ``.fmu``.  Raises ``ScenarioError`` for an
    unusable scenario and ``FmuBuildError`` for the rest."""
    from vbi_core.scenario import load_scenario

    from .engine import bridge_interface, identifier

    fmi_version = _check_version(fmi_version)
    out = _check_out(out)
    sc = load_scenario(scenario)
    check_referenced_files(sc, allow_outside_files)  # before the (long) preparation
    prep = prepare_for_fmu(sc)
    interface = bridge_interface(sc, prep.stepper)
    # start values of the outputs: the initial state
    from .engine import BridgeEngine

    names = [v["name"] for v in interface["variables"]]
    values = [v["start"] for v in interface["variables"]]
    model_id = "vbi_" + identifier(sc.name)
    stop = float(prep.n_steps * sc.dt_s)

    def extra(stage: Path, files: list) -> None:
        toml = bundle_scenario(sc, stage / "scenario", allow_outside=allow_outside_files)
        # the bundled scenario must load and give the same interface
        engine = BridgeEngine(toml, interface, values)
        engine.start(0.0, None, prepared=prep)
        for i, v in enumerate(interface["variables"]):
            if v["causality"] == "output":
                v["start"] = float(values[i])
        files.append(stage / "scenario")

    from vbi_core.provenance import provenance

    manifest = {
        "provenance": provenance(sc),
        "model_identifier": model_id,
        "description": f"vbi train-bridge interaction, scenario '{sc.name}': "
                       + (sc.description.strip().splitlines()[0] if sc.description.strip() else sc.name),
        "scenario": "scenario/scenario.toml",
        "interface": interface,
        "units": None,
        "default_experiment": {"start_time": 0.0, "stop_time": stop, "step_size": max(DEFAULT_STEP_S, sc.dt_s)},
    }
    manifest["units"] = _units(interface)
    assert len(names) == len(set(names)), "duplicate variable names"
    return _build("bridge", fmi_version, out, manifest, extra)


def build_irregularity_fmu(out, *, fmi_version="2", **parameters) -> Path:
    """Build the track-irregularity source FMU; ``parameters`` are the start
    values of its parameters (spectrum, seed, wavelength_min_m, wavelength_max_m,
    track_start_m, taper_m, scale, integrate_speed, start_position_m)."""
    from .engine import irregularity_interface

    fmi_version = _check_version(fmi_version)
    out = _check_out(out)
    try:
        interface = irregularity_interface(**parameters)
    except TypeError as exc:
        raise FmuBuildError(f"irregularity FMU: {exc}") from None
    manifest = {
        "model_identifier": "vbi_irregularity",
        "description": "vbi track-irregularity source: vertical, lateral and cross-level irregularity from a "
                       "built-in spectrum and seed, at a position input or along a track driven by a speed input",
        "interface": interface,
        "units": _units(interface),
        "default_experiment": {"start_time": 0.0, "stop_time": 10.0, "step_size": DEFAULT_STEP_S},
    }
    return _build("irregularity", fmi_version, out, manifest, lambda stage, files: None)
