"""The standalone FMU (``vbi fmu build NAME --standalone``): native code only.

References: the Python FMU of the same scenario driven with the same inputs and
communication steps (the same method, run by Python and by the standalone engine), the
FMU itself (save/restore against an uninterrupted run, FMI 2.0 against 3.0, a second
instance that never saw a refused call), the native CPU (for the runs under
``qemu-x86_64-static -cpu SandyBridge``), ``fmpy validate``.

Tolerance: 1e-9 of each output's peak over the run.  Accelerations get an absolute
floor on top: Newmark recovers them as ``a = a1 (q_new − q) − a4 v − a`` with
``a1 = 4/dt²``, so a round-off of one unit in the last place of the car coordinates
(the standalone engine condenses the car matrices in C, not with LAPACK: they agree to
~4e-15, tests/unit/test_standalone_condense.py) shows as ``a1 · ulp(|q|)`` in the
acceleration: ``_accel_floor`` below, 4 ulp of ``a1 · max(|q|, 1 m)`` (3.6e-9 m/s² at dt = 1 ms;
the differences measured are up to 7e-10 m/s²).
"""

from __future__ import annotations

import math
import os
import shutil
import subprocess
import sys
import zipfile
from pathlib import Path

import numpy as np
import pytest

pytest.importorskip("pythonfmu")
fmpy = pytest.importorskip("fmpy")

from fmpy import extract, read_model_description  # noqa: E402
from fmpy.fmi1 import FMICallException  # noqa: E402
from fmpy.validation import validate_fmu  # noqa: E402
from fmu_cases import CAR23_TOML  # noqa: E402
from test_fmu import IRR, Fmu2, _ecos_command, _errors, _signal  # noqa: E402

from fmu import build_bridge_fmu  # noqa: E402
from fmu.standalone.build import build_standalone_fmu  # noqa: E402
from vbi_core import ckernel  # noqa: E402
from vbi_core.model import prepare  # noqa: E402
from vbi_core.scenario import load_scenario  # noqa: E402

HERE = Path(__file__).resolve().parent
ROOT = HERE.parents[1]
FMI_ERROR = 3
H = 0.01
X86 = ckernel.platform.machine().lower() in ("x86_64", "amd64")


@pytest.fixture(scope="module")
def built(tmp_path_factory, car23_scenario):
    """The Python FMU and the standalone FMUs (FMI 2.0 through the CLI, FMI 3.0) of one scenario."""
    from vbi_cli.main import main

    d = tmp_path_factory.mktemp("sa-fmus")
    out = {"python": build_bridge_fmu(car23_scenario, d / "python.fmu")}
    assert main(["fmu", "build", str(car23_scenario), "--out", str(d / "native2.fmu"), "--standalone"]) == 0
    out["native2"] = d / "native2.fmu"
    out["native3"] = build_standalone_fmu(car23_scenario, d / "native3.fmu", fmi_version="3")
    out["scenario"] = car23_scenario
    return out


def _accel_floor(scenario) -> float:
    sc = load_scenario(scenario)
    st = prepare(sc, external_irregularity=True).stepper
    q = float(np.max(np.abs(st.buffers.state[0, : st.layout.n_cars * st.layout.n_free])))
    return 4 * np.finfo(float).eps * (4.0 / sc.dt_s ** 2) * max(q, 1.0)


def _inputs(t):
    """A speed ramp 25 → 35 m/s over 3 s and a smooth irregularity of a few mm."""
    return 25.0 + 10.0 * t / 3.0, _signal(t)


def _drive(f: Fmu2, steps):
    """Run an FMU through ``steps`` (communication step sizes); the outputs after each step."""
    rows = []
    for h in steps:
        v, u = _inputs(f.t)
        f.set(speed_m_s=v, **dict(zip(IRR, u)))
        assert f.step(h) == 0, _errors(f)
        rows.append(f.get(*f.outputs))
    return np.array(rows)


def _open(path, name="fmu") -> Fmu2:
    return Fmu2(path, name=name)


def _compare(got, ref, names, floor):
    """Names of outputs that differ by more than 1e-9 of their peak (+ the floor for accelerations)."""
    bad = []
    for j, n in enumerate(names):
        peak = float(np.max(np.abs(ref[:, j])))
        err = float(np.max(np.abs(got[:, j] - ref[:, j])))
        allowed = 1e-9 * peak + (floor if "accel" in n else 0.0)
        if not err <= allowed:
            bad.append((n, err, peak))
    return bad


# 3 s: 0.01 s steps, then a stretch of 0.0125 s (13 internal steps of 0.96 ms: other condensed
# matrices), then 0.01 s again
STEPS = [H] * 120 + [0.0125] * 80 + [H] * 80


def test_standalone_equals_the_python_fmu_over_3_s(built, car23_scenario):
    py, sa = _open(built["python"], "py"), _open(built["native2"], "sa")
    assert sa.outputs == py.outputs  # the same outputs, in the same order
    py.init()
    sa.init()
    start = np.array(sa.get(*sa.outputs)), np.array(py.get(*py.outputs))
    got, ref = _drive(sa, STEPS), _drive(py, STEPS)
    assert abs(sum(STEPS) - 3.0) < 1e-12 and abs(sa.t - 3.0) < 1e-9
    floor = _accel_floor(car23_scenario)
    assert floor < 1e-8, floor
    assert not _compare(np.vstack([start[0], got]), np.vstack([start[1], ref]), sa.outputs, floor)
    # a real run: the train crossed the span, the deck and the wheels moved
    names = sa.outputs
    assert got[-1, names.index("position_m")] > 80.0
    assert np.max(np.abs(ref[:, names.index("station_quarter_span_vertical_m")])) > 1e-4
    assert np.max(np.abs(ref[:, names.index("leading_wheel_Q_left_N")])) > 100.0
    py.close()
    sa.close()


def test_standalone_fmus_validate_and_hold_no_python(built):
    for key in ("native2", "native3"):
        assert validate_fmu(str(built[key])) == [], key
        with zipfile.ZipFile(built[key]) as z:
            names = z.namelist()
            assert not [n for n in names if n.endswith((".py", ".pyc", ".toml"))], names
            assert [n for n in names if n.startswith("resources/")] == ["resources/model.vbires"], names
    md = read_model_description(str(built["native2"]))
    assert md.coSimulation.canGetAndSetFMUstate and md.coSimulation.canSerializeFMUstate
    from vbi_core.provenance import provenance

    prov = provenance(load_scenario(str(built["scenario"])))
    assert prov["vbi_version"] in md.description and prov["scenario_sha256"] in md.description, md.description
    inputs = [v.name for v in md.modelVariables if v.causality == "input"]
    assert inputs == ["speed_m_s", *IRR]


def test_fmi3_standalone_runs_in_fmpy_like_fmi2(built):
    from fmpy.fmi3 import FMU3Slave

    md = read_model_description(str(built["native3"]))
    assert md.fmiVersion == "3.0"
    vr = {v.name: v.valueReference for v in md.modelVariables}
    f2 = _open(built["native2"], "sa2")
    f2.init()
    ref = _drive(f2, [H] * 50)
    logs = []
    f = FMU3Slave(guid=md.guid, unzipDirectory=extract(str(built["native3"])),
                  modelIdentifier=md.coSimulation.modelIdentifier, instanceName="sa3")
    f.instantiate(loggingOn=True, logMessage=lambda env, status, cat, msg: logs.append((status, msg.decode())))
    f.enterInitializationMode(startTime=0.0)
    f.exitInitializationMode()
    outs = [vr[n] for n in f2.outputs]
    rows, t = [], 0.0
    for _ in range(50):
        v, u = _inputs(t)
        f.setFloat64([vr["speed_m_s"]] + [vr[n] for n in IRR], [v, *u])
        f.doStep(t, H)
        t += H
        rows.append(list(f.getFloat64(outs)))
    assert np.array_equal(np.array(rows), ref)  # the same engine: bit for bit
    state = f.getFMUState()
    blob = f.serializeFMUState(state)
    f.setFloat64([vr["speed_m_s"]], [-1.0])
    with pytest.raises(FMICallException) as err:
        f.doStep(t, H)
    assert err.value.status == FMI_ERROR
    assert any("speed_m_s" in m for s, m in logs), logs
    f.setFMUState(f.deserializeFMUState(blob))
    f.freeFMUState(state)
    f.terminate()
    f.freeInstance()
    f2.close()


def test_save_restore_gives_identical_continuations(built):
    f = _open(built["native2"], "state")
    f.init()
    _drive(f, [H] * 30)
    state = f.fmu.getFMUstate()
    t_saved = f.t
    first = _drive(f, [H] * 40 + [0.0125] * 10)
    f.fmu.setFMUstate(state)
    f.t = t_saved
    assert np.array_equal(_drive(f, [H] * 40 + [0.0125] * 10), first)
    blob = f.fmu.serializeFMUstate(state)
    f.fmu.freeFMUstate(state)
    g = _open(built["native2"], "second")  # another instance continues from the serialized state
    g.init()
    g.fmu.setFMUstate(g.fmu.deSerializeFMUstate(blob))
    g.t = t_saved
    assert np.array_equal(_drive(g, [H] * 40 + [0.0125] * 10), first)
    # a damaged or foreign blob is refused and changes nothing
    damaged = bytearray(blob)
    damaged[len(damaged) // 2] ^= 0x10
    before = g.get(*g.outputs)
    with pytest.raises(FMICallException) as err:
        g.fmu.setFMUstate(g.fmu.deSerializeFMUstate(bytes(damaged)))
    assert err.value.status == FMI_ERROR and "checksum" in _errors(g)[-1]
    with pytest.raises(FMICallException):
        g.fmu.setFMUstate(g.fmu.deSerializeFMUstate(b"VBISTATE" + bytes(200)))
    assert g.get(*g.outputs) == before
    f.close()
    g.close()


def test_reset_starts_the_instance_afresh(built):
    f, fresh = _open(built["native2"], "reset"), _open(built["native2"], "fresh")
    f.init()
    _drive(f, [H] * 20)
    f.fmu.reset()
    f.t = 0.0
    f.init()
    fresh.init()
    assert np.array_equal(_drive(f, [H] * 20), _drive(fresh, [H] * 20))
    f.close()
    fresh.close()


def test_bad_inputs_refuse_the_step_and_change_nothing(built):
    f, twin = _open(built["native2"], "bad"), _open(built["native2"], "twin")
    for g in (f, twin):
        g.init()
        _drive(g, [H] * 10)
    for name, value in (("speed_m_s", -1.0), ("speed_m_s", math.nan), ("irregularity_lateral_m", math.inf),
                        ("irregularity_vertical_m", math.nan)):
        v, u = _inputs(f.t)
        f.set(speed_m_s=v, **dict(zip(IRR, u)))
        f.set(**{name: value})
        assert f.step(H) == FMI_ERROR, name
        assert name in _errors(f)[-1] and "not made" in _errors(f)[-1], _errors(f)[-1]
    with pytest.raises(FMICallException):
        f.fmu.setReal([f.vr["position_m"]], [1.0])  # an output
    with pytest.raises(FMICallException):
        f.fmu.setReal([10_000], [1.0])  # no such variable
    assert f.step(-H) == FMI_ERROR and f.step(math.inf) == FMI_ERROR
    assert np.array_equal(_drive(f, [H] * 10), _drive(twin, [H] * 10))  # as if the refused calls never were
    f.close()
    twin.close()


def test_a_solver_failure_ends_the_step_with_an_error_until_a_state_is_restored(built):
    f = _open(built["native2"], "fail")
    f.init()
    _drive(f, [H] * 5)
    saved = f.fmu.getFMUstate()
    status = 0
    for k in range(40):  # a 40 mm alignment kink: the wheels climb the flange
        f.set(speed_m_s=27.0, irregularity_lateral_m=0.04 * min(1.0, k / 3))
        status = f.step()
        if status:
            break
    assert status == FMI_ERROR
    assert any("flange climb" in m for m in _errors(f)), f.logs
    assert f.step() == FMI_ERROR and "earlier step" in _errors(f)[-1]
    f.fmu.setFMUstate(saved)  # a restored state goes on
    f.set(irregularity_lateral_m=0.0)
    assert f.step() == 0
    f.close()


def test_damaged_resources_or_guid_fail_instantiation_with_one_clear_line(built, tmp_path):
    md = read_model_description(str(built["native2"]))

    def instantiate(d, guid=md.guid):
        """fmpy instantiating the unpacked FMU in a process of its own: its exit code and the
        FMU's error lines on stderr (a refused instantiation must not take a host down)."""
        r = subprocess.run([sys.executable, "-c", INSTANTIATE, str(d), guid, md.coSimulation.modelIdentifier],
                           capture_output=True, text=True, timeout=120)
        return r.returncode, [ln for ln in r.stderr.splitlines() if ln.startswith("vbi FMU")]

    cases = (("flipped", lambda p: p.write_bytes(_flip(p.read_bytes())), "checksum"),
             ("truncated", lambda p: p.write_bytes(p.read_bytes()[:1000]), "checksum"),
             ("missing", lambda p: p.unlink(), "cannot open"),
             ("not ours", lambda p: p.write_bytes(b"hello" * 100), "damaged"))
    for tag, damage, words in cases:
        d = tmp_path / tag.replace(" ", "_")
        extract(str(built["native2"]), unzipdir=str(d))
        damage(d / "resources" / "model.vbires")
        code, lines = instantiate(d)
        assert code == 3 and len(lines) == 1, (tag, lines)
        assert "cannot start" in lines[0] and words in lines[0], (tag, lines)
    d = tmp_path / "guid"
    extract(str(built["native2"]), unzipdir=str(d))
    code, lines = instantiate(d, guid="{00000000-0000-0000-0000-000000000000}")
    assert code == 3 and len(lines) == 1 and "guid" in lines[0].lower(), lines
    assert instantiate(d) == (0, [])  # the same folder with its own GUID: whole, it starts


INSTANTIATE = """
import sys
from fmpy.fmi2 import FMU2Slave
d, guid, ident = sys.argv[1:]
f = FMU2Slave(guid=guid, unzipDirectory=d, modelIdentifier=ident, instanceName="dmg")
try:
    f.instantiate(loggingOn=True)
except Exception as exc:
    print("refused:", exc)
    sys.exit(3)
sys.exit(0)
"""


def _flip(data: bytes) -> bytes:
    b = bytearray(data)
    b[len(b) // 3] ^= 0x01
    return bytes(b)


# ---------------------------------------------------------------------------- no Python anywhere
def _host(tmp_path) -> Path:
    cc = ckernel._compiler()
    if cc is None:
        pytest.skip("no C compiler")
    exe = tmp_path / "fmi2_host"
    subprocess.run([cc, "-O2", "-std=c99", "-o", str(exe), str(ROOT / "fmu" / "standalone" / "fmi2_host.c"), "-ldl", "-lm"], check=True)
    return exe


def _unpacked(fmu: Path, d: Path):
    extract(str(fmu), unzipdir=str(d))
    md = read_model_description(str(fmu))
    lib = next((d / "binaries" / "linux64").glob("*.so"))
    n_out = sum(v.causality == "output" for v in md.modelVariables)
    return lib, (d / "resources").as_uri(), md.guid, n_out


def _run_host(prefix, exe, lib, uri, guid, n_out, steps=50, env=None):
    r = subprocess.run([*map(str, prefix), str(exe), str(lib), uri, guid, str(n_out), str(steps), str(H)],
                       capture_output=True, text=True, timeout=600, env=env)
    assert r.returncode == 0, (prefix, r.stderr[-3000:])
    return np.array([[float(x) for x in line.split()] for line in r.stdout.splitlines()]), r.stderr


@pytest.mark.skipif(not X86 or sys.platform != "linux", reason="the standalone FMU is built for Linux x86-64")
def test_runs_in_a_process_without_python_and_in_ecos(built, tmp_path):
    exe = _host(tmp_path)
    lib, uri, guid, n_out = _unpacked(built["native2"], tmp_path / "u")
    for what in (exe, lib):
        ldd = subprocess.run(["ldd", str(what)], capture_output=True, text=True).stdout
        assert "python" not in ldd.lower(), ldd
    bare = {"PATH": "/usr/bin:/bin", "LD_DEBUG": "libs"}  # no PYTHONHOME, PYTHONPATH, LD_PRELOAD
    rows, err = _run_host((), exe, lib, uri, guid, n_out, env=bare)
    loaded = [ln for ln in err.splitlines() if "calling init:" in ln]
    assert loaded and not [ln for ln in loaded if "python" in ln.lower()], loaded
    assert rows.shape == (50, n_out) and np.all(np.isfinite(rows))
    # ecos (ecospy's command-line master), with no Python in its environment
    ecos, _env = _ecos_command(tmp_path)
    env = {"PATH": "/usr/bin:/bin", "HOME": str(tmp_path), "LD_LIBRARY_PATH": _env.get("LD_LIBRARY_PATH", ""),
           "LD_DEBUG": "libs"}
    run = subprocess.run([str(ecos), "simulate", "--path", str(built["native2"]), "--stopTime", "0.5", "--stepSize",
                          str(H), "--noParallel"], env=env, cwd=tmp_path, capture_output=True, text=True, timeout=300)
    assert run.returncode == 0, run.stdout[-2000:] + run.stderr[-2000:]
    inits = [ln for ln in run.stderr.splitlines() if "calling init:" in ln]
    assert any("_native.so" in ln for ln in inits) and not [ln for ln in inits if "python" in ln.lower()], inits
    tables = list(tmp_path.glob("*.csv"))
    assert tables, list(tmp_path.iterdir())
    lines = tables[0].read_text().strip().splitlines()
    assert len(lines) > 40, lines[:3]
    header = [h.strip() for h in lines[0].split(",")]
    col = next(i for i, h in enumerate(header) if h.split("::")[-1].startswith("position_m["))
    assert float(lines[-1].split(",")[col]) > float(lines[1].split(",")[col]) + 10.0  # the train moved


@pytest.mark.slow
@pytest.mark.skipif(not X86 or sys.platform != "linux", reason="emulates x86-64 CPUs")
def test_runs_under_sandybridge_emulation_and_agrees_with_the_native_cpu(tmp_path):
    from test_fmu_host import _qemu

    qemu = _qemu()
    exe = _host(tmp_path)
    fmu = build_standalone_fmu("train-simple-span", tmp_path / "tss.fmu")
    lib, uri, guid, n_out = _unpacked(fmu, tmp_path / "u")
    emulated, _ = _run_host((qemu, "-cpu", "SandyBridge"), exe, lib, uri, guid, n_out)
    base_env = dict(os.environ, VBI_KERNEL_VARIANT="x86-64")
    baseline, _ = _run_host((), exe, lib, uri, guid, n_out, env=base_env)
    native, _ = _run_host((), exe, lib, uri, guid, n_out)
    assert emulated.shape == (50, n_out) and np.max(np.abs(emulated)) > 1.0
    # the emulated CPU has no AVX2/AVX-512: the engine runs its baseline kernel there, the same
    # code as the native CPU's baseline, so the same numbers bit for bit
    assert np.array_equal(emulated, baseline)
    # the native CPU's faster variant sums in another order: 1e-9 of each peak + the accelerations' floor
    names = [v.name for v in read_model_description(str(fmu)).modelVariables if v.causality == "output"]
    assert not _compare(emulated, native, names, _accel_floor("train-simple-span"))


def test_build_refuses_the_detailed_model_and_bad_out(car23_scenario, tmp_path):
    detailed = tmp_path / "detailed.toml"
    shutil.copytree(car23_scenario.parent / "modes", tmp_path / "modes")
    detailed.write_text(CAR23_TOML + '\n[model]\nwheel_rail = "detailed"\n')
    for args in ([str(detailed), "--out", str(tmp_path / "d.fmu")], [str(car23_scenario), "--out", str(tmp_path / "x.zip")]):
        r = subprocess.run([sys.executable, "-m", "vbi_cli.main", "fmu", "build", *args, "--standalone"],
                           capture_output=True, text=True, timeout=300)
        assert r.returncode == 2 and len(r.stderr.strip().splitlines()) == 1, r.stderr
        assert "Traceback" not in r.stderr
    assert not list(tmp_path.glob("*.fmu"))


@pytest.mark.skipif(shutil.which("valgrind") is None or not X86, reason="valgrind is not installed")
def test_a_lifecycle_under_valgrind_has_no_invalid_access_or_leak(built, tmp_path):
    exe = _host(tmp_path)
    lib, uri, guid, n_out = _unpacked(built["native2"], tmp_path / "u")
    r = subprocess.run(["valgrind", "--error-exitcode=9", "--leak-check=full", "--errors-for-leak-kinds=definite",
                        "-q", str(exe), str(lib), uri, guid, str(n_out), "20", str(H)],
                       capture_output=True, text=True, timeout=600)
    assert r.returncode == 0, r.stderr[-3000:]
    assert len(r.stdout.splitlines()) == 20


def test_standalone_bridge_fed_by_the_irregularity_source_in_libcosim(built, car23_scenario, tmp_path):
    """OSP libcosim as the master: the track-irregularity source FMU → the standalone bridge FMU
    equals the stepper fed the signal the bridge received."""
    from test_fmu import Direct, _track_into_bridge

    from fmu import build_irregularity_fmu

    pytest.importorskip("libcosimpy")
    track_fmu = build_irregularity_fmu(tmp_path / "track.fmu", spectrum="FRA6", seed=7, track_start_m=-0.5,
                                       integrate_speed=True, start_position_m=0.0)
    v = load_scenario(car23_scenario).speed_at(0.0)
    ex, b, obs, bvr = _track_into_bridge(built["native2"], track_fmu, v, bridge_speed=True)
    names = ["position_m", "car1_carbody_lateral_accel_m_s2", "car1_carbody_vertical_accel_m_s2",
             "leading_wheel_Q_left_N", "leading_wheel_P_right_N", "station_quarter_span_lateral_m",
             "station_quarter_span_vertical_accel_m_s2", "max_derailment_coefficient", "max_unloading_ratio"]
    ref = Direct(car23_scenario)
    got, exp = [], []
    for _ in range(60):
        assert ex.step()
        fed = obs.last_real_values(b, [bvr[n] for n in IRR])  # what the bridge used in this step
        got.append(obs.last_real_values(b, [bvr[n] for n in names]))
        exp.append(ref.outputs(ref.step(H, v, tuple(fed)), names))
    got, exp = np.array(got), np.array(exp)
    assert np.max(np.abs(exp[:, names.index("leading_wheel_Q_left_N")])) > 100.0  # the track is really irregular
    assert not _compare(got, exp, names, _accel_floor(car23_scenario))
