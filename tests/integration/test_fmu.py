"""The bridge FMU and the irregularity-source FMU against independent references.

References: the same crossing driven directly on ``vbi_core``'s ``Stepper`` (the
inputs pushed and the internal steps cut by a separate implementation of the
documented rules, the peaks computed here from ``Stepper.sample()`` at every
internal step); fmpy's validator; ``vbi_core.irregularity.sample_irregularity``
for the source FMU; three FMI hosts (fmpy, OSP libcosim, the Ecos ``ecos``
command).  Nothing here asserts on wall time.
"""

from __future__ import annotations

import csv
import math
import os
import shutil
import subprocess
import sys
import sysconfig
import textwrap
import zipfile
from ctypes import byref
from pathlib import Path

import numpy as np
import pytest

pytest.importorskip("pythonfmu")
fmpy = pytest.importorskip("fmpy")

from fmpy import extract, read_model_description  # noqa: E402
from fmpy.fmi1 import FMICallException  # noqa: E402
from fmpy.fmi2 import (  # noqa: E402
    FMU2Slave,
    fmi2CallbackAllocateMemoryTYPE,
    fmi2CallbackFreeMemoryTYPE,
    fmi2CallbackFunctions,
    fmi2CallbackLoggerTYPE,
)
from fmpy.validation import validate_fmu  # noqa: E402

from fmu import build_bridge_fmu, build_irregularity_fmu  # noqa: E402
from fmu.build import FmuBuildError  # noqa: E402
from vbi_core.irregularity import sample_irregularity  # noqa: E402
from vbi_core.runner import prepare  # noqa: E402
from vbi_core.scenario import load_scenario  # noqa: E402

H = 0.01  # communication step
IRR = ("irregularity_vertical_m", "irregularity_lateral_m", "irregularity_cross_level_m")
FMI_ERROR, FMI_FATAL = 3, 4  # a failed FMI 2.0 step: fmi2Error (the guard turns pythonfmu's fmi2Discard into it)


# ---------------------------------------------------------------------------- scenarios and FMUs
@pytest.fixture(scope="module")
def fmus(tmp_path_factory, car23_scenario):
    d = tmp_path_factory.mktemp("fmus")
    out = {}
    # the CLI path (vbi fmu build) for one of them
    from vbi_cli.main import main

    assert main(["fmu", "build", "fryba-moving-force", "--out", str(d / "fryba.fmu")]) == 0
    out["fryba"] = d / "fryba.fmu"
    out["vbi2d"] = build_bridge_fmu("vbi2d-sprung-mass", d / "vbi2d.fmu")
    out["car23"] = build_bridge_fmu(car23_scenario, d / "car23.fmu")
    out["track"] = build_irregularity_fmu(d / "track.fmu", spectrum="FRA6", seed=7, track_start_m=-0.5,
                                          integrate_speed=True, start_position_m=0.0)
    return out


@pytest.fixture(scope="module")
def fmu3(tmp_path_factory):
    pytest.importorskip("pythonfmu3")
    d = tmp_path_factory.mktemp("fmi3")
    return build_bridge_fmu("vbi2d-sprung-mass", d / "vbi2d3.fmu", fmi_version=3)


_LOGS: dict[str, list] = {}
_COUNT = [0]


def _log_message(env, name, status, category, message):
    _LOGS.setdefault((name or b"").decode(), []).append(
        (int(status), (category or b"").decode(), (message or b"").decode()))


# fmpy's native logger proxy keeps one Python logger for the process: route by instance name
_CALLBACKS = None


def _callbacks():
    global _CALLBACKS
    if _CALLBACKS is None:
        from fmpy import calloc, free
        from fmpy.logging import addLoggerProxy

        cb = fmi2CallbackFunctions()
        cb.logger = fmi2CallbackLoggerTYPE(_log_message)
        cb.allocateMemory = fmi2CallbackAllocateMemoryTYPE(calloc)
        cb.freeMemory = fmi2CallbackFreeMemoryTYPE(free)
        addLoggerProxy(byref(cb))
        _CALLBACKS = cb
    return _CALLBACKS


class Fmu2:
    """An FMI 2.0 instance through fmpy, its log lines collected."""

    def __init__(self, path, unzipdir=None, name="fmu"):
        self.md = read_model_description(str(path))
        self.dir = unzipdir or extract(str(path))
        self.vr = {v.name: v.valueReference for v in self.md.modelVariables}
        self.outputs = [v.name for v in self.md.modelVariables if v.causality == "output"]
        _COUNT[0] += 1
        self.name = f"{name}{_COUNT[0]}"
        self.logs: list[tuple[int, str, str]] = _LOGS.setdefault(self.name, [])
        self.fmu = FMU2Slave(guid=self.md.guid, unzipDirectory=self.dir,
                             modelIdentifier=self.md.coSimulation.modelIdentifier, instanceName=self.name)
        self.fmu.instantiate(callbacks=_callbacks(), loggingOn=True)
        self.t = 0.0

    def init(self, stop=None, **values):
        self.fmu.setupExperiment(startTime=0.0, stopTime=stop)
        self.fmu.enterInitializationMode()
        self.set(**values)
        self.fmu.exitInitializationMode()

    def set(self, **values):
        for k, v in values.items():
            vr = [self.vr[k]]
            if isinstance(v, bool):
                self.fmu.setBoolean(vr, [v])
            elif isinstance(v, int):
                self.fmu.setInteger(vr, [v])
            elif isinstance(v, str):
                self.fmu.setString(vr, [v])
            else:
                self.fmu.setReal(vr, [float(v)])

    def get(self, *names):
        return self.fmu.getReal([self.vr[n] for n in names])

    def step(self, h=H) -> int:
        try:
            self.fmu.doStep(self.t, h)
        except FMICallException as exc:
            return exc.status
        self.t += h
        return 0

    def close(self):
        try:
            self.fmu.terminate()
        except FMICallException:
            pass
        self.fmu.freeInstance()


def _errors(f: Fmu2) -> list[str]:
    return [m for s, c, m in f.logs if s >= FMI_ERROR]


# ---------------------------------------------------------------------------- the reference
def _substeps(h, dt):
    """The documented rule, implemented separately: equal steps no longer than dt."""
    n = max(1, math.ceil(round(h / dt, 9)))
    sub = h / n
    return n, (dt if math.isclose(sub, dt, rel_tol=1e-9) else sub)


class Direct:
    """The same crossing on vbi_core's Stepper, with peaks over every internal step."""

    def __init__(self, scenario, speed=None):
        self.sc = load_scenario(scenario)
        if speed is not None:  # the FMU starts at its speed input
            self.sc = self.sc.replace(train=self.sc.train.replace(speed_m_s=float(speed), speed_profile=None))
        self.st = prepare(self.sc, external_irregularity=True).stepper
        self.p0 = 0.5 * self.st.static_wheelset_load_N
        self.derail = 0.0
        self.unload = 0.0
        self._peaks(self.st.sample())

    def _peaks(self, s):
        p, q = s.wheel_vertical_N, s.wheel_lateral_N
        for c, w, side in np.ndindex(p.shape):
            if not np.isfinite(p[c, w, side]):
                continue
            self.unload = max(self.unload, (self.p0[c, w] - p[c, w, side]) / self.p0[c, w])
            if np.isfinite(q[c, w, side]):
                self.derail = max(self.derail, abs(q[c, w, side]) / p[c, w, side] if p[c, w, side] > 0 else math.inf)

    def step(self, h, speed, irr=(0.0, 0.0, 0.0)):
        st = self.st
        st.irregularity.push(st.position_m, irr)
        n, dt = _substeps(h, self.sc.dt_s)
        for _ in range(n):
            st.step(dt, speed)
            s = st.sample()
            self._peaks(s)
        return s

    def outputs(self, s, names, lead=0):
        """The FMU's outputs, by name, from a Sample."""
        stations = [st.name for st in self.st.bridge.stations]
        out = {"position_m": s.position_m, "max_derailment_coefficient": self.derail,
               "max_unloading_ratio": self.unload}
        for i, nm in enumerate(stations):
            key = "".join(ch if ch.isalnum() else "_" for ch in nm).strip("_")
            out[f"station_{key}_vertical_m"] = s.station_vertical_m[i]
            out[f"station_{key}_lateral_m"] = s.station_lateral_m[i]
            out[f"station_{key}_vertical_accel_m_s2"] = s.station_vertical_accel_m_s2[i]
            out[f"station_{key}_lateral_accel_m_s2"] = s.station_lateral_accel_m_s2[i]
        for c in range(len(s.carbody_lateral_accel_m_s2)):
            out[f"car{c + 1}_carbody_lateral_accel_m_s2"] = s.carbody_lateral_accel_m_s2[c]
            out[f"car{c + 1}_carbody_vertical_accel_m_s2"] = s.carbody_vertical_accel_m_s2[c]
        for side, nm in ((0, "left"), (1, "right")):
            out[f"leading_wheel_P_{nm}_N"] = s.wheel_vertical_N[0, lead, side]
            q = s.wheel_lateral_N[0, lead, side]
            out[f"leading_wheel_Q_{nm}_N"] = q if np.isfinite(q) else 0.0
        return [float(out[n]) for n in names]


def _signal(t):
    return (2e-3 * math.sin(2 * math.pi * 1.7 * t), 1.5e-3 * math.sin(2 * math.pi * 1.1 * t + 0.4),
            1e-3 * math.sin(2 * math.pi * 0.9 * t + 1.0))


def _assert_series_close(got, ref, names, rtol=1e-9):
    got, ref = np.asarray(got), np.asarray(ref)
    for j, n in enumerate(names):
        scale = max(np.max(np.abs(ref[:, j])), 1e-300)
        np.testing.assert_allclose(got[:, j], ref[:, j], rtol=rtol, atol=1e-10 * scale, err_msg=n)


# ---------------------------------------------------------------------------- build and validate
def test_built_fmus_validate(fmus, fmu3):
    for key in ("fryba", "vbi2d", "car23", "track"):
        assert validate_fmu(str(fmus[key])) == [], key
    assert validate_fmu(str(fmu3)) == []


def test_model_description_units_initial_and_capabilities(fmus, car23_scenario):
    md = read_model_description(str(fmus["car23"]))
    assert md.fmiVersion == "2.0"
    cs = md.coSimulation
    assert cs.canGetAndSetFMUstate and cs.canSerializeFMUstate and cs.canHandleVariableCommunicationStepSize
    by = {v.name: v for v in md.modelVariables}
    for name in ("speed_m_s", *IRR):
        assert by[name].causality == "input"
    assert by["speed_m_s"].unit == "m/s" and by["irregularity_lateral_m"].unit == "m"
    assert by["use_builtin_irregularity"].causality == "parameter" and by["use_builtin_irregularity"].type == "Boolean"
    assert by["spectrum"].type == "String" and by["spectrum"].start == "FRA6"
    assert by["seed"].type == "Integer" and int(by["seed"].start) == 3
    outs = [v for v in md.modelVariables if v.causality == "output"]
    assert all(v.initial == "exact" and v.unit and v.description for v in outs)
    names = {v.name for v in outs}
    for n in ("position_m", "station_span1_mid_vertical_m", "station_quarter_span_lateral_accel_m_s2",
              "car1_carbody_lateral_accel_m_s2", "car1_carbody_vertical_accel_m_s2", "max_derailment_coefficient",
              "max_unloading_ratio", "leading_wheel_P_left_N", "leading_wheel_Q_right_N"):
        assert n in names, n
    assert {u.name for u in md.unitDefinitions} >= {"m", "m/s", "m/s2", "N", "1"}
    # the initial state as start values: the static wheel load
    st = prepare(load_scenario(car23_scenario), external_irregularity=True).stepper
    p0 = 0.5 * st.static_wheelset_load_N[0, 0]
    assert float(by["leading_wheel_P_left_N"].start) == pytest.approx(p0, rel=1e-9)


def test_the_code_is_bundled_as_it_is(fmus):
    """Plain copies, nothing rewritten: vbi_core imports itself relatively and the
    engine imports the copy beside it; an absolute vbi_core reference stops the build."""
    from fmu import build

    with zipfile.ZipFile(fmus["track"]) as z:
        pkg = next(n.split("/")[1] for n in z.namelist() if n.startswith("resources/_vbi_"))
        assert z.read(f"resources/{pkg}/engine.py") == build.ENGINE.read_bytes()
        assert z.read(f"resources/{pkg}/vbi_core/irregularity.py") == (build._core_dir() / "irregularity.py").read_bytes()
        assert z.read(f"resources/vbi_slave_base_{pkg[len('_vbi_'):]}.py") == build.SLAVE_BASE.read_bytes()
    src = "from vbi_core.errors import VbiError\nfrom .errors import VbiError\np = files(\"vbi_core\")\n"
    assert build._absolute_core_refs(src, "x.py") == ["x.py:1", "x.py:3"]


def test_scenario_and_its_files_are_inside_the_fmu(fmus, car23_scenario, tmp_path):
    with zipfile.ZipFile(fmus["car23"]) as z:
        names = z.namelist()
        bundled = z.read("resources/scenario/files/span32.modes.csv")
        toml = z.read("resources/scenario/scenario.toml").decode()
        pkgs = {n.split("/")[1] for n in names if n.startswith("resources/_vbi_")}
    assert bundled == (car23_scenario.parent / "modes" / "span32.modes.csv").read_bytes()
    assert 'file = "files/span32.modes.csv"' in toml
    assert len(pkgs) == 1
    pkg = pkgs.pop()
    assert f"resources/{pkg}/vbi_core/stepper.py" in names and f"resources/{pkg}/engine.py" in names
    # the FMU runs with the original files gone: copy the scenario away and build from the copy
    d = tmp_path / "moved"
    shutil.copytree(car23_scenario.parent, d)
    path = build_bridge_fmu(d / "car23.toml", tmp_path / "moved.fmu")
    shutil.rmtree(d)
    f = Fmu2(path)
    f.init()
    assert f.step() == 0
    f.close()


def test_build_errors_are_vbi_errors(tmp_path):
    from vbi_core.errors import ScenarioError

    with pytest.raises(ScenarioError):
        build_bridge_fmu("no-such-scenario", tmp_path / "x.fmu")
    with pytest.raises(FmuBuildError, match=r"\.fmu"):
        build_bridge_fmu("fryba-moving-force", tmp_path / "x.zip")
    from vbi_cli.main import main

    assert main(["fmu", "build", "no-such-scenario", "--out", str(tmp_path / "y.fmu")]) == 2
    assert not (tmp_path / "y.fmu").exists()


# ---------------------------------------------------------------------------- FMU == direct stepper
@pytest.mark.parametrize("case", ["vbi2d", "car23"])
def test_speed_ramp_through_fmpy_equals_direct_stepper(fmus, car23_scenario, case):
    scenario = "vbi2d-sprung-mass" if case == "vbi2d" else car23_scenario
    ref = Direct(scenario)
    f = Fmu2(fmus[case])
    f.init()
    names = [n for n in f.outputs]
    v0 = ref.sc.speed_at(0.0)
    # a speed ramp; a few odd communication steps (not multiples of dt) on the way
    steps = [H] * 20 + [0.0125, 0.003, 0.0177] + [H] * 17
    got, exp = [], []
    t = 0.0
    for h in steps:
        v = v0 * (1.0 - 0.4 * t)  # decelerating
        u = _signal(t)
        f.set(speed_m_s=v, **dict(zip(IRR, u)))
        assert f.step(h) == 0, f.logs
        got.append(f.get(*names))
        exp.append(ref.outputs(ref.step(h, v, u), names))
        t += h
    f.close()
    _assert_series_close(got, exp, names)
    got = np.asarray(got)
    col = {n: j for j, n in enumerate(names)}
    assert np.ptp(got[:, col["position_m"]]) > 5.0
    if case == "car23":  # the lateral outputs are alive
        assert np.max(np.abs(got[:, col["car1_carbody_lateral_accel_m_s2"]])) > 1e-4
        assert np.max(np.abs(got[:, col["leading_wheel_Q_left_N"]])) > 100.0
        assert got[-1, col["max_derailment_coefficient"]] > 0.0
    assert got[-1, col["max_unloading_ratio"]] > 0.0


def test_builtin_irregularity_standalone(fmus, car23_scenario):
    """use_builtin_irregularity: the scenario's irregularity with another seed, equal to
    vbi_core's batch stepper with that irregularity."""

    from vbi_core.scenario import build_bridge, build_irregularity, run_extent
    from vbi_core.stepper import Stepper

    f = Fmu2(fmus["car23"])
    f.init(stop=0.3, use_builtin_irregularity=True, seed=11)
    sc = load_scenario(car23_scenario).with_overrides(seed=11)
    bridge = build_bridge(sc)
    start, _ = run_extent(sc, bridge)
    v = sc.speed_at(0.0)
    spec_sc = sc.replace(train=sc.train.replace(speed_m_s=1.25 * v))  # the FMU samples 1.25 x the travel at the top speed over the stop time
    irr = build_irregularity(spec_sc, bridge, start, 0.3)
    from vbi_core.scenario import build_contact

    st = Stepper(sc.build_train(), bridge, contact_table=build_contact(sc), irregularity=irr, start_position_m=start,
                 speed_m_s=v, dt_s=sc.dt_s)
    names = ["position_m", "car1_carbody_lateral_accel_m_s2", "leading_wheel_Q_left_N", "station_span1_mid_vertical_m"]
    got, exp = [], []
    for _ in range(30):
        assert f.step() == 0
        got.append(f.get(*names))
        for _ in range(10):
            st.step(sc.dt_s, v)
        s = st.sample()
        exp.append([s.position_m, s.carbody_lateral_accel_m_s2[0], s.wheel_lateral_N[0, 0, 0], s.station_vertical_m[0]])
    f.close()
    _assert_series_close(got, exp, names)
    assert np.max(np.abs(np.asarray(got)[:, 2])) > 100.0


# ---------------------------------------------------------------------------- state
def test_save_step_restore_step_gives_identical_outputs(fmus):
    f = Fmu2(fmus["car23"])
    f.init()
    v = 27.0
    for k in range(5):
        f.set(speed_m_s=v, **dict(zip(IRR, _signal(k * H))))
        f.step()
    state = f.fmu.getFMUstate()
    t_saved = f.t

    def run():
        rows = []
        for k in range(4):
            f.set(speed_m_s=v - k, **dict(zip(IRR, _signal(0.3 + k * H))))
            assert f.step() == 0
            rows.append(f.get(*f.outputs))
        return rows

    first = run()
    f.fmu.setFMUstate(state)
    f.t = t_saved
    assert run() == first  # bit for bit
    blob = f.fmu.serializeFMUstate(state)
    f.fmu.freeFMUstate(state)
    # a second instance picks the serialized state up
    g = Fmu2(fmus["car23"], name="second")
    g.init()
    restored = g.fmu.deSerializeFMUstate(blob)
    g.fmu.setFMUstate(restored)
    g.t = t_saved
    f.close()
    f = g
    assert run() == first
    g.close()


# ---------------------------------------------------------------------------- bad input and failures
def test_negative_speed_and_nan_irregularity_refuse_the_step(fmus):
    f = Fmu2(fmus["vbi2d"])
    ref = Fmu2(fmus["vbi2d"], name="ref")
    for x in (f, ref):
        x.init()
        x.step()
    f.set(speed_m_s=-3.0)
    assert f.step() == FMI_ERROR
    assert any("speed_m_s = -3.0" in m and "finite and >= 0" in m for m in _errors(f)), f.logs
    assert any(c == "logStatusError" for s, c, m in f.logs)
    f.set(speed_m_s=25.0, irregularity_vertical_m=float("nan"))
    assert f.step() == FMI_ERROR
    assert any("irregularity_vertical_m = nan" in m for m in _errors(f)), f.logs
    # the refused steps changed nothing: the instance goes on like one that never saw them
    f.set(irregularity_vertical_m=0.0)
    assert f.step() == 0 and ref.step() == 0
    assert f.get(*f.outputs) == ref.get(*ref.outputs)
    f.close()
    ref.close()


def test_solver_failure_ends_the_step_with_an_error_not_a_crash(fmus):
    f = Fmu2(fmus["car23"])
    f.init()
    status = 0
    for k in range(40):  # a 40 mm alignment kink: the wheels climb the flange
        f.set(irregularity_lateral_m=0.04 * min(1.0, k / 3))
        status = f.step()
        if status:
            break
    assert status == FMI_ERROR
    assert any("flange climb" in m for m in _errors(f)), f.logs
    assert f.step() == FMI_ERROR  # the instance stays stopped
    assert "earlier error" in _errors(f)[-1]
    f.close()


def test_damaged_resources_give_an_error_status_with_a_clear_log_line(fmus, tmp_path):
    def damaged(tag, damage):
        d = tmp_path / tag
        extract(str(fmus["car23"]), unzipdir=str(d))
        damage(d / "resources" / "scenario")
        f = Fmu2(fmus["car23"], unzipdir=str(d))
        with pytest.raises(FMICallException) as err:
            f.init()  # logs the reason; the guard answers fmi2Error (pythonfmu itself can only say OK)
        assert err.value.status == FMI_ERROR
        at_init = list(_errors(f))
        assert f.step() == FMI_ERROR  # every step fails, with the reason
        assert f.step() == FMI_ERROR
        f.close()
        return at_init, _errors(f)

    at_init, errors = damaged("toml", lambda r: (r / "scenario.toml").write_text("[run\ndt_s = = 1\n"))
    assert len(at_init) == 1 and "cannot be initialised" in at_init[0] and "not valid TOML" in at_init[0], at_init
    assert len(errors) == 3 and all("not valid TOML" in m for m in errors)

    def cut(r):
        modes = r / "files" / "span32.modes.csv"
        modes.write_text(modes.read_text()[:400])

    at_init, errors = damaged("modes", cut)
    assert "span32.modes.csv" in at_init[0] and len(errors) == 3, at_init


def test_host_vbi_core_does_not_shadow_the_bundled_one(fmus, tmp_path):
    """A host that has imported another vbi_core (here one that refuses to be used)."""
    fake = tmp_path / "fake" / "vbi_core"
    fake.mkdir(parents=True)
    (fake / "__init__.py").write_text("raise ImportError('the host vbi_core must not be used by the FMU')\n")
    script = textwrap.dedent(f"""
        import sys
        try:
            import vbi_core  # the host's: refuses
        except ImportError:
            pass
        from fmpy import simulate_fmu
        r = simulate_fmu({str(fmus['vbi2d'])!r}, stop_time=0.1, output_interval=0.01,
                         output=['position_m', 'leading_wheel_P_left_N'])
        assert 'vbi_core' not in sys.modules
        assert any(m.startswith('_vbi_') and m.endswith('.vbi_core.stepper') for m in sys.modules)
        print(r['position_m'][-1], r['leading_wheel_P_left_N'][-1])
    """)
    env = dict(os.environ, PYTHONPATH=str(tmp_path / "fake"))
    run = subprocess.run([sys.executable, "-c", script], env=env, cwd=tmp_path, capture_output=True, text=True,
                         timeout=120)
    assert run.returncode == 0, run.stdout + run.stderr
    position, p_left = map(float, run.stdout.split()[-2:])
    ref = Direct("vbi2d-sprung-mass")
    for _ in range(10):
        s = ref.step(H, ref.sc.speed_at(0.0))
    assert position == pytest.approx(s.position_m, rel=1e-12)
    assert p_left == pytest.approx(s.wheel_vertical_N[0, 0, 0], rel=1e-9)


# ---------------------------------------------------------------------------- FMI 3.0
def test_fmi3_build_runs_like_the_stepper_and_reports_errors(fmu3):
    from fmpy.fmi3 import FMU3Slave

    md = read_model_description(str(fmu3))
    assert md.fmiVersion == "3.0" and md.coSimulation.canGetAndSetFMUstate
    vr = {v.name: v.valueReference for v in md.modelVariables}
    logs = []
    f = FMU3Slave(guid=md.guid, unzipDirectory=extract(str(fmu3)), modelIdentifier=md.coSimulation.modelIdentifier,
                  instanceName="f3")
    f.instantiate(loggingOn=True, logMessage=lambda env, status, cat, msg: logs.append((status, msg.decode())))
    f.enterInitializationMode(startTime=0.0)
    f.exitInitializationMode()
    ref = Direct("vbi2d-sprung-mass")
    names = ["position_m", "station_span1_mid_vertical_m", "car1_carbody_vertical_accel_m_s2", "leading_wheel_P_left_N",
             "max_unloading_ratio"]
    got, exp = [], []
    t = 0.0
    for k in range(30):
        v, u = 25.0 - 2.0 * t, _signal(t)
        f.setFloat64([vr["speed_m_s"]] + [vr[n] for n in IRR], [v, *u])
        f.doStep(t, H)
        t += H
        got.append(list(f.getFloat64([vr[n] for n in names])))
        exp.append(ref.outputs(ref.step(H, v, u), names))
        if k == 19:
            state = f.getFMUState()
            saved = (len(got), t)
    _assert_series_close(got, exp, names)
    f.setFMUState(state)
    n, t = saved
    again = []
    for k in range(n, 30):
        v, u = 25.0 - 2.0 * t, _signal(t)
        f.setFloat64([vr["speed_m_s"]] + [vr[n_] for n_ in IRR], [v, *u])
        f.doStep(t, H)
        t += H
        again.append(list(f.getFloat64([vr[n_] for n_ in names])))
    assert again == got[n:]
    f.setFloat64([vr["speed_m_s"]], [-1.0])
    with pytest.raises(FMICallException) as err:
        f.doStep(t, H)
    assert err.value.status == FMI_ERROR
    assert any("speed_m_s = -1.0" in m for s, m in logs), logs
    f.terminate()
    f.freeInstance()


# ---------------------------------------------------------------------------- irregularity source
def test_irregularity_source_equals_vbi_core_sample(tmp_path):
    path = build_irregularity_fmu(tmp_path / "src.fmu", spectrum="german-high", seed=5, track_start_m=10.0,
                                  taper_m=20.0)
    assert validate_fmu(str(path)) == []
    f = Fmu2(path)
    f.init()
    ref = sample_irregularity("german-high", 10.0, 1400.0, 5, dx_m=0.05, taper_m=20.0)  # another range
    names = list(IRR)
    for x in (0.0, 10.0, 12.34, 29.99, 100.0, 509.99, 510.0, 511.3, 1200.0):
        f.set(position_m=x)  # direct feedthrough: no step needed
        got = f.get(*names)
        want = ref.at(np.array([x]))[0, :3] if x >= 10.0 else np.zeros(3)
        np.testing.assert_allclose(got, want, rtol=1e-9, atol=1e-12 * 1e-2, err_msg=str(x))
    assert max(abs(v) for v in f.get(*names)) > 1e-4
    f.close()


def test_irregularity_source_integrates_the_speed(fmus):
    f = Fmu2(fmus["track"])
    f.init(speed_m_s=20.0)
    ref = sample_irregularity("FRA6", -0.5, 50.0, 7, dx_m=0.05, taper_m=20.0)
    x = 0.0
    for k in range(25):
        f.set(speed_m_s=20.0 + k)
        assert f.step() == 0
        x += (20.0 + k) * H
        assert f.get("track_position_m")[0] == pytest.approx(x, abs=1e-12)
        np.testing.assert_allclose(f.get(*IRR), ref.at(np.array([x]))[0, :3], rtol=1e-9, atol=1e-15)
    f.close()


# ---------------------------------------------------------------------------- libcosim
def _libcosim():
    pytest.importorskip("libcosimpy")
    from libcosimpy.CosimExecution import CosimExecution
    from libcosimpy.CosimLogging import CosimLogLevel, log_output_level
    from libcosimpy.CosimObserver import CosimObserver
    from libcosimpy.CosimSlave import CosimLocalSlave

    log_output_level(CosimLogLevel.ERROR)
    return CosimExecution, CosimObserver, CosimLocalSlave


def _vrs(path):
    return {v.name: v.valueReference for v in read_model_description(str(path)).modelVariables}


def _track_into_bridge(bridge_fmu, track_fmu, speed_m_s: float, *, bridge_speed: bool = False):
    """A libcosim execution of the irregularity-source FMU feeding the bridge FMU's irregularity inputs
    (the source starts at the bridge's start position, -0.5 m, scale 2); ``bridge_speed``: also give the
    bridge its speed input (the standalone FMU has no speed parameter).  Returns (execution, bridge slave,
    last-value observer, the bridge's value references)."""
    CosimExecution, CosimObserver, CosimLocalSlave = _libcosim()
    bvr, ivr = _vrs(bridge_fmu), _vrs(track_fmu)
    ex = CosimExecution.from_step_size(int(round(H * 1e9)))
    b = ex.add_local_slave(CosimLocalSlave(fmu_path=str(bridge_fmu), instance_name="bridge"))
    i = ex.add_local_slave(CosimLocalSlave(fmu_path=str(track_fmu), instance_name="track"))
    if bridge_speed:
        ex.real_initial_value(b, bvr["speed_m_s"], speed_m_s)
    ex.real_initial_value(i, ivr["speed_m_s"], speed_m_s)
    ex.real_initial_value(i, ivr["start_position_m"], -0.5)
    ex.real_initial_value(i, ivr["scale"], 2.0)
    for name in IRR:
        ex.connect_real_variables(i, ivr[name], b, bvr[name])
    obs = CosimObserver.create_last_value()
    ex.add_observer(obs)
    return ex, b, obs, bvr


def test_bridge_fmu_runs_under_libcosim(fmus):
    CosimExecution, CosimObserver, CosimLocalSlave = _libcosim()
    vr = _vrs(fmus["fryba"])
    ex = CosimExecution.from_step_size(int(round(H * 1e9)))
    b = ex.add_local_slave(CosimLocalSlave(fmu_path=str(fmus["fryba"]), instance_name="bridge"))
    ex.real_initial_value(b, vr["speed_m_s"], 30.0)
    obs = CosimObserver.create_last_value()
    ex.add_observer(obs)
    names = ["position_m", "station_span1_mid_vertical_m", "station_span1_mid_vertical_accel_m_s2"]
    ref = Direct("fryba-moving-force", speed=30.0)
    got, exp = [], []
    for _ in range(40):
        assert ex.step()
        got.append(obs.last_real_values(b, [vr[n] for n in names]))
        exp.append(ref.outputs(ref.step(H, 30.0), names))
    _assert_series_close(got, exp, names)


def test_cosimulation_irregularity_source_to_bridge_in_libcosim(fmus, car23_scenario):
    """Source FMU -> bridge FMU in libcosim == the stepper fed the signal the bridge received,
    and that signal is the source's track at the bridge's position."""
    v = load_scenario(car23_scenario).speed_at(0.0)
    ex, b, obs, bvr = _track_into_bridge(fmus["car23"], fmus["track"], v)
    names = ["position_m", "car1_carbody_lateral_accel_m_s2", "car1_carbody_vertical_accel_m_s2",
             "leading_wheel_Q_left_N", "leading_wheel_P_right_N", "station_span1_mid_lateral_m",
             "max_derailment_coefficient"]
    ref = Direct(car23_scenario)
    track = sample_irregularity("FRA6", -0.5, 100.0, 7, dx_m=0.05, taper_m=20.0)
    got, exp = [], []
    for k in range(40):
        x_start = ref.st.position_m
        assert ex.step()
        fed = obs.last_real_values(b, [bvr[n] for n in IRR])  # what the bridge used in this step
        np.testing.assert_allclose(fed, 2.0 * track.at(np.array([x_start]))[0, :3], rtol=1e-6, atol=1e-12)
        got.append(obs.last_real_values(b, [bvr[n] for n in names]))
        exp.append(ref.outputs(ref.step(H, v, tuple(fed)), names))
    _assert_series_close(got, exp, names)
    assert max(abs(r[3]) for r in got) > 100.0


# ---------------------------------------------------------------------------- a host that is not Python
def _ecos_command(tmp_path):
    import importlib.util

    spec = importlib.util.find_spec("ecospy")  # not imported: its library needs libtbb on the loader path
    if spec is None or not spec.origin:
        pytest.skip("ecospy is not installed")
    exe = Path(spec.origin).parent / "binaries" / "ecos"
    if not exe.is_file():
        pytest.skip("ecospy has no ecos command for this platform")
    if not os.access(exe, os.X_OK):
        copy = tmp_path / "ecos"
        shutil.copy2(exe, copy)
        copy.chmod(0o755)
        exe = copy
    libdir = sysconfig.get_config_var("LIBDIR")
    libpython = Path(libdir) / (sysconfig.get_config_var("INSTSONAME") or "")
    if not libpython.is_file():
        pytest.skip(f"no shared libpython at {libpython} (a static Python cannot host pythonfmu outside Python)")
    tbb_dirs = [d for d in {os.path.join(sys.prefix, "lib"), os.path.join(sys.base_prefix, "lib"), libdir}
                if os.path.exists(os.path.join(d, "libtbb.so.12"))]
    env = dict(os.environ)
    env.update({
        "LD_PRELOAD": str(libpython),
        "PYTHONHOME": sys.base_prefix,
        "PYTHONPATH": os.pathsep.join(p for p in sys.path if p.endswith("site-packages")),
        "LD_LIBRARY_PATH": os.pathsep.join(tbb_dirs + [env.get("LD_LIBRARY_PATH", "")]).strip(os.pathsep),
        "_ROS_WHEELS_BOOTSTRAP_COMPLETE": "1",  # a .pth hook on some machines re-executes the interpreter
    })
    probe = subprocess.run([str(exe), "--version"], env=env, capture_output=True, text=True, timeout=60)
    if probe.returncode != 0:
        pytest.skip(f"the ecos command does not start here ({probe.stderr.strip()[:200]}); pip install tbb")
    return exe, env


@pytest.mark.parametrize("version", ["2", "3"])
def test_ecos_command_runs_the_fmu(fmus, tmp_path, version, request):
    exe, env = _ecos_command(tmp_path)
    path = fmus["vbi2d"] if version == "2" else request.getfixturevalue("fmu3")
    run = subprocess.run([str(exe), "simulate", "--path", str(path), "--stopTime", "0.3", "--stepSize",
                          str(H), "--noParallel"], env=env, cwd=tmp_path, capture_output=True, text=True, timeout=300)
    assert run.returncode == 0, run.stdout[-2000:] + run.stderr[-2000:]
    csvs = list(tmp_path.glob("*.csv"))
    assert csvs, run.stdout[-2000:]
    with open(csvs[0]) as fh:
        rows = list(csv.reader(fh, skipinitialspace=True))
    head = [h.split("::")[-1].split("[")[0] for h in rows[0]]
    data = {}
    for j, h in enumerate(head):
        try:
            data[h] = np.array([float(r[j]) for r in rows[1:]])
        except ValueError:  # the string parameter
            pass
    ref = Direct("vbi2d-sprung-mass")
    v = ref.sc.speed_at(0.0)
    names = ["position_m", "leading_wheel_P_left_N", "station_span1_mid_vertical_m"]
    exp = [ref.outputs(ref.st.sample(), names)]
    for _ in range(len(data["time"]) - 1):
        exp.append(ref.outputs(ref.step(H, v), names))
    exp = np.asarray(exp)
    np.testing.assert_allclose(data["time"], H * np.arange(len(exp)), atol=1e-9)
    assert len(exp) >= 30
    for j, n in enumerate(names):  # the CSV has 6 decimals
        np.testing.assert_allclose(data[n], exp[:, j], rtol=0, atol=6e-7, err_msg=n)
    assert np.ptp(data["leading_wheel_P_left_N"]) > 10.0


# ---------------------------------------------------------------------------- benchmark helper
@pytest.mark.slow
def test_overhead_ratio_reports_medians():
    from fmu.bench import overhead_ratio

    r = overhead_ratio("fryba-moving-force", 0.2, repeats=2)
    assert set(r) >= {"fmu_s", "direct_s", "ratio", "repeats", "internal_steps_per_step"}
    assert r["repeats"] == 2 and r["internal_steps_per_step"] == 20
    assert r["ratio"] == pytest.approx(r["fmu_s"] / r["direct_s"])
    assert r["fmu_s"] in r["fmu_runs_s"] or len(r["fmu_runs_s"]) % 2 == 0


@pytest.mark.requires("pythonfmu3")
def test_fmi3_irregularity_source(tmp_path):
    from fmpy.fmi3 import FMU3Slave

    path = build_irregularity_fmu(tmp_path / "src3.fmu", fmi_version=3, spectrum="FRA4", seed=2)
    assert validate_fmu(str(path)) == []
    md = read_model_description(str(path))
    vr = {v.name: v.valueReference for v in md.modelVariables}
    f = FMU3Slave(guid=md.guid, unzipDirectory=extract(str(path)), modelIdentifier=md.coSimulation.modelIdentifier,
                  instanceName="src3")
    f.instantiate()
    f.enterInitializationMode(startTime=0.0)
    f.exitInitializationMode()
    ref = sample_irregularity("FRA4", 0.0, 300.0, 2, dx_m=0.05, taper_m=20.0)
    for x in (5.0, 77.7, 250.0):
        f.setFloat64([vr["position_m"]], [x])
        f.doStep(0.0, H)
        np.testing.assert_allclose(f.getFloat64([vr[n] for n in IRR]), ref.at(np.array([x]))[0, :3], rtol=1e-9,
                                   atol=1e-15)
    f.terminate()
    f.freeInstance()
