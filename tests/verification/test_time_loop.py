"""The compiled time loop (one kernel call per block of steps, output rows and
full-rate peaks written by the kernel) against the numpy step, the reference,
run one step at a time through the recorder and the peak tracker.

Agreement is |c − numpy| <= 1e-9 · max|numpy| of the field, plus an absolute
floor for the fields that are differences of nearly equal numbers and cross
zero: a Newmark acceleration is 4/dt² times a difference of two displacements,
so a displacement round-off of a few 1e-16 m becomes ~1e-9 m/s² whatever the
implementation (ACCEL_FLOOR = 4/dt² · 2e-15 m, 8e-9 m/s² at dt = 1 ms); the wheel
unloading ratio of a car off the bridge is round-off around zero (1e-9).
"""

from __future__ import annotations

from dataclasses import replace

import numpy as np
import pytest

from vbi_core import ckernel
from vbi_core.model import prepare
from vbi_core.record import SampleBlock, _concat
from vbi_core.runner import advance, run_loop
from vbi_core.scenario import builtin_path, load_scenario
from vbi_core.sinks import MemorySink, PeakTracker
from vbi_core.vehicle_library import car_23dof, make_train, two_axle_sprung_mass

pytestmark = pytest.mark.skipif(ckernel.load() is None, reason="the C step kernel is not built")

REL = 1e-9


def _floor(field: str, dt_s: float) -> float:
    if "accel" in field:
        return 4.0 / dt_s**2 * 2e-15
    if "unloading" in field:
        return 1e-9
    return 0.0


@pytest.fixture
def numpy_path(monkeypatch):
    """Builds steppers on the numpy path inside the ``with``; the C path outside."""

    class _Switch:
        def __enter__(self):
            monkeypatch.setenv("VBI_KERNEL", "numpy")
            monkeypatch.setattr(ckernel, "_LIB_TRIED", False)

        def __exit__(self, *exc):
            monkeypatch.delenv("VBI_KERNEL")
            monkeypatch.setattr(ckernel, "_LIB_TRIED", False)

    return _Switch()


def _run(sc, train=None, *, every_step_history: bool):
    """run_loop with an in-memory history and the peak tracker only (nothing else
    full-rate, so the C path captures only the output rows unless asked)."""
    prep = prepare(sc, train=train)
    memory, peaks = MemorySink(), PeakTracker()
    full = [peaks]
    if every_step_history:
        everything = MemorySink()
        full.append(everything)
    for s in (memory, *full):
        s.open(prep.meta)
    run_loop(prep.stepper, prep.stepper.recorder, sc, prep.n_steps, full, [memory], prep.output_every,
             label="test", progress=False)
    return prep.stepper, memory.history(), peaks


def _assert_close(field: str, a: np.ndarray, b: np.ndarray, dt_s: float) -> None:
    assert a.shape == b.shape, field
    assert np.array_equal(np.isnan(a), np.isnan(b)), field
    if not np.isfinite(b).any():
        return
    ok = np.isfinite(b)
    assert np.array_equal(a[~ok], b[~ok], equal_nan=True), field  # inf where a wheel is unloaded to zero
    err = np.max(np.abs(a[ok] - b[ok]), initial=0.0)
    limit = REL * np.max(np.abs(b[ok]), initial=0.0) + _floor(field, dt_s)
    assert err <= limit, f"{field}: {err:.3e} > {limit:.3e}"


_PEAK_FIELDS = ("st_min", "st_max", "st_lat", "st_acc_v", "st_acc_l", "cb_v", "cb_l", "q_max", "h_max", "qp_max",
                "unload_max")


def _peak_field(name: str) -> str:
    """The tolerance class of a peak (see _floor)."""
    if name == "unload_max":
        return "unloading"
    return "accel" if name in ("st_acc_v", "st_acc_l", "cb_v", "cb_l") else name


def _compare_runs(sc, numpy_path, train=None, every_step_history=False):
    st_c, hist_c, peaks_c = _run(sc, train, every_step_history=every_step_history)
    assert st_c.kernel == "c"
    with numpy_path:
        st_n, hist_n, peaks_n = _run(sc, train, every_step_history=every_step_history)
    assert st_n.kernel == "numpy"
    assert set(hist_c) == set(hist_n)
    assert len(hist_n["time_s"]) > 10
    for field in hist_n:
        _assert_close(field, hist_c[field], hist_n[field], sc.dt_s)
    for name in _PEAK_FIELDS:
        _assert_close(_peak_field(name), getattr(peaks_c, name), getattr(peaks_n, name), sc.dt_s)
    return st_c, hist_c, peaks_c


def test_uniform_train_time_loop_equals_the_numpy_step(numpy_path):
    sc = load_scenario("train-simple-span").with_overrides(duration_s=1.2)
    st, hist, peaks = _compare_runs(sc, numpy_path)
    assert st.steps == 1200
    assert np.all(np.diff(hist["time_s"]) > 0)
    assert peaks.q_max.max() > 100.0  # the wheels are loaded laterally: the force law was exercised


def test_the_kernel_capture_of_output_rows_equals_full_rate_capture_decimated(numpy_path):
    sc = load_scenario("train-simple-span").with_overrides(duration_s=0.6)
    _, only_rows, peaks_rows = _run(sc, every_step_history=False)
    _, full, peaks_full = _run(sc, every_step_history=True)
    for field in only_rows:
        np.testing.assert_array_equal(only_rows[field], full[field], err_msg=field)
    for name in _PEAK_FIELDS:
        np.testing.assert_array_equal(getattr(peaks_rows, name), getattr(peaks_full, name), err_msg=name)


def test_mixed_train_time_loop_equals_the_numpy_step(numpy_path):
    # cars of different types and sizes: padded coordinates and wheelsets, cars without lateral contact
    stiff = car_23dof({"k2z": 2.0e5}, name="stiff-car")
    wagon = two_axle_sprung_mass(3.0e4, 1.0e6, 2.0e6, 5.0e4, 8.0, name="wagon")
    train = make_train([car_23dof(), wagon, stiff, car_23dof()])
    sc = load_scenario("train-simple-span").with_overrides(duration_s=1.2)
    _compare_runs(sc, numpy_path, train=train, every_step_history=True)


@pytest.mark.parametrize("n_cars", [3, 5, 11])
def test_identical_cars_time_loop_equals_the_numpy_step(numpy_path, n_cars):
    # the kernel puts identical cars side by side against their shared matrices: in blocks of four (W's
    # remainder path, whose z columns it still uses: five cars leave one to it, and the cars' runs of on-bridge
    # rows end inside the blocks) and in panels of 4 or 8 cars for the factored products (three cars pad a
    # panel of four, eleven fill one of eight and pad a second)
    train = make_train([car_23dof()] * n_cars)
    sc = load_scenario("train-simple-span").with_overrides(duration_s=1.2)
    st, _, peaks = _compare_runs(sc, numpy_path, train=train, every_step_history=True)
    assert st.dims.n_cars == n_cars and st.kernel == "c"
    ctx = st._kernel.ctx
    assert ctx.w_stride == 0 and ctx.cp_stride == 0 and bool(ctx.cp_val)  # one shared car matrix, factored
    assert peaks.q_max.max() > 100.0


def test_varying_speed_time_loop_equals_the_numpy_step(numpy_path):
    # braking from 100 to 60 km/h: the condensed system is rebuilt every 2 % of speed,
    # so blocks split at each rebuild
    sc = load_scenario("train-simple-span").with_overrides(duration_s=1.2)
    sc = sc.replace(train=replace(sc.train, speed_profile=((0.0, 0.2, 1.2), (27.8, 27.8, 16.7))))
    st, hist, _ = _compare_runs(sc, numpy_path)
    assert hist["speed_m_s"][-1] == pytest.approx(16.7)
    assert len(st._cache) >= 5  # many rebuilds happened (the cache holds at most 17)


def test_the_steppers_own_mode_order_is_invisible_outside(numpy_path, monkeypatch):
    # the stepper holds each support pattern's modes side by side (vbi_core.stepper.mode_order; the simple
    # spans: vertical, then lateral, then torsional modes, where the bridge interleaves them by frequency) and
    # everything that leaves it is in the bridge's order: the C path so, against the numpy step run in the
    # bridge's own order, every output field, every peak and the modal state
    from vbi_core import stepper as stepper_module

    sc = load_scenario("train-simple-span").with_overrides(duration_s=1.5)
    stepper_module._MODE_TABLES.clear()
    try:
        st_c, hist_c, peaks_c = _run(sc, every_step_history=True)
        n = st_c.dims.n_modes
        assert st_c.kernel == "c" and not np.array_equal(st_c.mode_order, np.arange(n))
        # the support is taken from the shapes alone (the slopes of a zero column are zero): all three tables'
        from vbi_core.system import mode_support

        np.testing.assert_array_equal(st_c.mode_support, mode_support(st_c.modes, st_c.mode_d1, st_c.mode_d2))
        monkeypatch.setattr(stepper_module, "mode_order", lambda support: np.arange(len(support)))
        stepper_module._MODE_TABLES.clear()
        with numpy_path:
            st_n, hist_n, peaks_n = _run(sc, every_step_history=True)
        assert st_n.kernel == "numpy" and np.array_equal(st_n.mode_order, np.arange(n))
    finally:
        stepper_module._MODE_TABLES.clear()
    assert np.abs(hist_n["modal_displacement"]).max() > 0
    for field in hist_n:
        _assert_close(field, hist_c[field], hist_n[field], sc.dt_s)
    for name in _PEAK_FIELDS:
        _assert_close(_peak_field(name), getattr(peaks_c, name), getattr(peaks_n, name), sc.dt_s)
    for row in range(3):
        _assert_close("accel" if row == 2 else "state", st_c.bridge_state[row], st_n.bridge_state[row], sc.dt_s)


def _external_run(seed: int, chunks: int, substeps: int):
    """The FMU's pattern: push the irregularity at the leading wheelset, advance substeps."""
    sc = load_scenario("train-simple-span").with_overrides(duration_s=1.0)
    prep = prepare(sc, external_irregularity=True)
    st = prep.stepper
    rng = np.random.default_rng(seed)
    blocks = []
    rec = st.recorder
    first = rec.capture()
    assert first is None
    speed = sc.speed_at(0.0)
    for _ in range(chunks):
        st.irregularity.push(st.position_m, tuple(1e-3 * rng.standard_normal(3)))
        advance(st, sc.dt_s, np.full(substeps, speed), on_block=blocks.append)
    blocks.append(rec.flush())
    data = blocks[0]
    for b in blocks[1:]:
        data = _concat(data, b)
    return st, prep.meta, data.data


def test_external_irregularity_time_loop_equals_the_numpy_step(numpy_path):
    st_c, meta, rows_c = _external_run(5, 40, 25)
    assert st_c.kernel == "c"
    with numpy_path:
        st_n, _, rows_n = _external_run(5, 40, 25)
    assert st_n.kernel == "numpy"
    assert len(rows_n["time_s"]) == 1001
    for field in rows_n:
        _assert_close(field, rows_c[field], rows_n[field], 1e-3)
    # the kernel's full-rate peaks (from the first step: no restart_peaks here) against
    # the tracker over every step of the numpy path
    mine = st_c.peaks()
    tracker = PeakTracker()
    tracker.open(meta)
    tracker.write_block(SampleBlock({k: v[1:] for k, v in rows_n.items()}))
    for name in _PEAK_FIELDS:
        _assert_close(_peak_field(name), mine[name], getattr(tracker, name), 1e-3)
    assert np.abs(rows_n["wheel_lateral_N"][:, 0]).max() > 100.0


def _single_rows(sc, train=None):
    prep = prepare(sc, train=train)
    st = prep.stepper
    st.restart_peaks()
    blocks = [b for b in [st.recorder.capture()] if b is not None]
    st.recorder.advance(sc.dt_s, np.full(prep.n_steps, sc.speed_at(0.0)), every=prep.output_every,
                        on_block=blocks.append)
    blocks.append(st.recorder.flush())
    data = blocks[0]
    for b in blocks[1:]:
        data = _concat(data, b)
    return data.data, st.peaks()


def _lockstep_equals_single_runs(scs, train=None, check=None) -> list:
    """Run ``scs`` as one lockstep batch and hold the samples ``check`` (default all) to their single runs,
    every output field and every peak; returns the steppers."""
    from vbi_core.lockstep import LockstepBatch

    preps = [prepare(sc, train=train) for sc in scs]
    batch = LockstepBatch([p.stepper for p in preps])
    batch.restart_peaks()
    blocks = {s: [b] if b is not None else [] for s, b in enumerate(batch.capture())}
    dt = scs[0].dt_s
    batch.advance(dt, np.full(preps[0].n_steps, scs[0].speed_at(0.0)), every=preps[0].output_every,
                  on_block=lambda s, b: blocks[s].append(b))
    assert not batch.failures
    for s in range(len(scs)) if check is None else check:
        blocks[s].append(preps[s].stepper.recorder.flush())
        data = blocks[s][0]
        for b in blocks[s][1:]:
            data = _concat(data, b)
        ref, ref_peaks = _single_rows(scs[s], train=train)
        for field in ref:
            _assert_close(field, data.data[field], ref[field], dt)
        for name, v in preps[s].stepper.peaks().items():
            _assert_close(_peak_field(name), v, ref_peaks[name], dt)
    return [p.stepper for p in preps]


@pytest.mark.parametrize("n_samples", [3, 11])
def test_lockstep_samples_equal_their_single_runs(n_samples):
    # 3 samples: one panel of 4 columns; 11: two panels of 8 (16 columns, 5 of them padding), every product's
    # panel code at its widest
    base = load_scenario("train-simple-span").with_overrides(duration_s=1.0)
    scs = [base.with_value("irregularity.seed", 11), base.with_value("irregularity.seed", 12),
           base.with_value("irregularity.spectrum", "FRA5").with_value("irregularity.seed", 13)]
    scs += [base.with_value("irregularity.seed", 14 + k) for k in range(n_samples - 3)]
    steppers = _lockstep_equals_single_runs(scs)
    # the samples differ (their irregularities do): the comparison is not trivial
    a, b = (np.asarray(st.sample().wheel_lateral_N) for st in steppers[:2])
    assert np.nanmax(np.abs(a - b)) > 1.0


def test_lockstep_products_over_the_modes_each_row_meets_equal_the_full_products_to_the_bit():
    # the simple spans' vertical, lateral and torsional modes: each interface component's rows of Φ meet only
    # some modes (vbi_core.system.mode_support), and the batch's products skip the others, whose entries are
    # zero; each sum is then the full sum without its zero terms, so a batch told that every mode reaches every
    # component (the full products) gives the same numbers to the bit
    from vbi_core.lockstep import LockstepBatch

    base = load_scenario("train-simple-span").with_overrides(duration_s=1.2)

    def run(full: bool):
        preps = [prepare(base.with_value("irregularity.seed", 60 + s)) for s in range(5)]
        assert len(np.unique(preps[0].stepper.mode_support)) == 3  # z only, y only, roll and y
        batch = LockstepBatch([p.stepper for p in preps])
        if full:
            for p in preps:
                binding = p.stepper._kernel
                binding._set("mode_support", np.full(p.stepper.dims.n_modes, 7, dtype=binding.keep["piv"].dtype))
        batch.restart_peaks()
        batch.capture()
        rows = {s: [] for s in range(len(preps))}
        batch.advance(base.dt_s, np.full(preps[0].n_steps, base.speed_at(0.0)), every=1,
                      on_block=lambda s, b: rows[s].append(np.array(b.data["modal_displacement"])))
        assert not batch.failures and batch.shared_products
        return [(p.stepper.state.copy(), p.stepper.peaks(), np.concatenate(rows[s])) for s, p in enumerate(preps)]

    for (state, peaks, q), (state_f, peaks_f, q_f) in zip(run(False), run(True)):
        assert np.abs(q).max() > 0.0
        np.testing.assert_array_equal(q, q_f)
        np.testing.assert_array_equal(state, state_f)
        for name in peaks:
            np.testing.assert_array_equal(peaks[name], peaks_f[name])


def test_a_large_lockstep_batch_shares_its_products():
    # more samples than the bounded per-object cache holds entries (each sample's set-up binds factors of its
    # own condensed system): when the factors lived there, the lead's were pushed out and rebuilt for the
    # others, so the kernel found contexts that differ and stepped the samples one by one (2.4x the time per
    # sample-step at 32); they now live as long as their system (derived.per_object_for_life)
    from vbi_core.derived import CACHE_SIZE
    from vbi_core.lockstep import LockstepBatch

    base = load_scenario("train-simple-span").with_overrides(duration_s=0.05)
    preps = [prepare(base.with_value("irregularity.seed", 40 + s)) for s in range(CACHE_SIZE + 2)]
    batch = LockstepBatch([p.stepper for p in preps])
    batch.capture()
    batch.advance(base.dt_s, np.full(10, base.speed_at(0.0)), every=preps[0].output_every)
    assert not batch.failures and batch.shared_products


def test_lockstep_samples_of_a_mixed_train_equal_their_single_runs():
    # cars of different types (each its own condensed matrices) and 5 samples: the batch's products run car by
    # car with per-car matrices, over 8 columns of which 3 are padding
    stiff = car_23dof({"k2z": 2.0e5}, name="stiff-car")
    wagon = two_axle_sprung_mass(3.0e4, 1.0e6, 2.0e6, 5.0e4, 8.0, name="wagon")
    train = make_train([car_23dof(), wagon, stiff, car_23dof()])
    base = load_scenario("train-simple-span").with_overrides(duration_s=1.0)
    _lockstep_equals_single_runs([base.with_value("irregularity.seed", 21 + s) for s in range(5)], train=train,
                                 check=(0, 4))


def test_lockstep_samples_on_track_tables_of_different_grids_equal_their_single_runs(tmp_path):
    # a measured irregularity (its own range and grid) beside a spectral sample: the batch cannot find the
    # track row once for both (batch_track_state) and takes each sample's own; each equals its single run
    x = np.arange(-40.0, 260.0, 0.25)
    rows = "\n".join(f"{v:.3f}, {2e-3 * np.sin(v / 7.0):.6e}, {1e-3 * np.cos(v / 11.0):.6e}" for v in x)
    (tmp_path / "measured.csv").write_text("x_m, vertical_m, lateral_m\n" + rows + "\n")
    head, _, _ = builtin_path("train-simple-span").read_text().partition("[irregularity]")
    (tmp_path / "measured.toml").write_text(head + '[irregularity]\nspectrum = "file"\nfile = "measured.csv"\n')
    scs = [load_scenario("train-simple-span").with_overrides(duration_s=1.0).with_value("irregularity.seed", 31),
           load_scenario(str(tmp_path / "measured.toml")).with_overrides(duration_s=1.0)]
    steppers = _lockstep_equals_single_runs(scs)
    a, b = (st._kernel.ctx for st in steppers)
    assert (a.track_scale, a.track_offset) != (b.track_scale, b.track_offset)  # the grids do differ


def test_a_failing_lockstep_sample_stops_alone():
    from vbi_core.lockstep import LockstepBatch

    base = load_scenario("train-simple-span").with_overrides(duration_s=1.0)
    scs = [base, base.with_value("irregularity.scale", 60.0)]  # 60 x FRA 6: the wheels climb the flange
    preps = [prepare(sc) for sc in scs]
    batch = LockstepBatch([p.stepper for p in preps])
    batch.capture()
    batch.advance(base.dt_s, np.full(preps[0].n_steps, base.speed_at(0.0)), every=preps[0].output_every)
    assert list(batch.failures) == [1]
    assert "flange" in str(batch.failures[1])
    ref, _ = _single_rows(base)
    preps[0].stepper.recorder.flush()
    assert preps[0].stepper.steps == preps[0].n_steps
    # the batch forms its products for all samples at once (another order of the sums than the single
    # run's matrix-vector products), so the survivor equals its single run to round-off, within the
    # module's bound (REL of the field's peak; a force has no absolute floor), not to the bit
    _assert_close("wheel_lateral_N", np.asarray(preps[0].stepper.sample().wheel_lateral_N),
                  np.asarray(SampleBlock(ref).row(len(ref["time_s"]) - 1).wheel_lateral_N), base.dt_s)


def test_the_samples_after_a_failed_one_go_on_with_their_own_irregularity():
    # the failing sample first: the live samples are then 1 and 2, not 0 and 1, and each must go on reading
    # its own irregularity (the batch keeps the samples' tables side by side, a row of all samples together)
    from vbi_core.lockstep import LockstepBatch

    base = load_scenario("train-simple-span").with_overrides(duration_s=1.0)
    scs = [base.with_value("irregularity.scale", 60.0), base.with_value("irregularity.seed", 71),
           base.with_value("irregularity.seed", 72)]
    preps = [prepare(sc) for sc in scs]
    batch = LockstepBatch([p.stepper for p in preps])
    assert batch._track_lanes is not None
    batch.capture()
    batch.advance(base.dt_s, np.full(preps[0].n_steps, base.speed_at(0.0)), every=preps[0].output_every)
    assert list(batch.failures) == [0]
    for s in (1, 2):
        ref, _ = _single_rows(scs[s])
        preps[s].stepper.recorder.flush()
        assert preps[s].stepper.steps == preps[s].n_steps
        _assert_close("wheel_lateral_N", np.asarray(preps[s].stepper.sample().wheel_lateral_N),
                      np.asarray(SampleBlock(ref).row(len(ref["time_s"]) - 1).wheel_lateral_N), base.dt_s)


def test_tables_kept_for_an_objects_life_go_with_it():
    # per_object_for_life has no bound (a bounded cache dropped the lead's factors): its entries must then
    # leave with their object, or a long campaign worker would keep every condensed system's tables
    import gc

    from vbi_core import derived

    class Owner:
        pass

    builds = []

    def build(o):
        builds.append(1)
        return np.arange(3.0)

    obj = Owner()
    first = derived.per_object_for_life("test table", obj, build)
    assert derived.per_object_for_life("test table", obj, build) is first
    assert len(builds) == 1 and not first.flags.writeable
    key = ("test table", id(obj))
    assert key in derived._FOR_LIFE
    del obj
    gc.collect()
    assert key not in derived._FOR_LIFE
