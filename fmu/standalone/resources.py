"""What the standalone FMU's native engine reads: ``resources/model.vbires``.

Everything that needs Python is done here, at build time, from the same stepper the
Python FMU builds (``vbi_core.model.prepare`` with an external irregularity): the
layout's constant car matrices (the engine condenses them itself for every step size
and reference speed, ``condense.c``), the contact's tables and coefficients, the FE
mode shapes of the bridge (the engine tabulates them along the track as
``vbi_core.system.mode_line`` does), the stations' shapes, the static start and the
variable table.  The engine holds the same arithmetic as the Python FMU; nothing in
the file is code.

Format (little-endian; ``engine.c`` reads it): ``b"VBIRES1\\n"``, the entry count
(u64), one 96-byte directory entry per array — name (48 bytes, NUL-padded ASCII),
kind (u32: 1 float64, 2 int64, 3 UTF-8 text), ndim (u32), shape (4 × u64), offset of
the data from the start of the file (u64) — then the data, each array 8-byte aligned,
then :func:`checksum` (u64) of every byte before it.
"""

from __future__ import annotations

import struct

import numpy as np

from vbi_core.constants import CREEP_SPEED_FLOOR_M_S, DIVERGENCE_LIMIT, SPEED_REBUILD_TOLERANCE
from vbi_core.record import station_shapes
from vbi_core.system import MODE_TABLE_DX_M

MAGIC = b"VBIRES1\n"
_ENTRY = struct.Struct("<48sII4QQ")
_KINDS = {"f8": 1, "i8": 2, "text": 3}

# the engine's variable codes (engine.c: enum var_code)
INPUT_CODES = {"speed_m_s": 0, "irregularity_vertical_m": 1, "irregularity_lateral_m": 2,
               "irregularity_cross_level_m": 3}
OUTPUT_CODES = {"position_m": 10, "station_vertical_m": 11, "station_lateral_m": 12,
                "station_vertical_accel_m_s2": 13, "station_lateral_accel_m_s2": 14,
                "carbody_lateral_accel_m_s2": 15, "carbody_vertical_accel_m_s2": 16,
                "max_derailment_coefficient": 17, "max_unloading_ratio": 18,
                "wheel_vertical_N": 19, "wheel_lateral_N": 20}
# the Python FMU's parameters that choose its built-in irregularity: the standalone FMU
# takes the irregularity from its inputs only
PYTHON_ONLY = ("use_builtin_irregularity", "spectrum", "seed")


def checksum(data: bytes) -> int:
    """The file's integrity check (``engine.c`` computes the same): the sum over its
    little-endian 64-bit words ``w_k`` (the data is a whole number of them) of
    ``w_k (2k + 1)``, modulo 2^64, exclusive-or the word count.  It tells a damaged or
    truncated file from a whole one; it is not a signature (the engine checks every
    size and index it reads in any case)."""
    words = np.frombuffer(data, dtype="<u8")
    weights = np.arange(len(words), dtype=np.uint64) * np.uint64(2) + np.uint64(1)
    with np.errstate(over="ignore"):
        total = int(np.sum(words * weights, dtype=np.uint64))
    return total ^ len(words)


def pack(entries: dict[str, object]) -> bytes:
    """The file of ``entries`` (name -> float64 array, int64 array, or str)."""
    items = []
    for name, value in entries.items():
        if len(name.encode()) >= 48:
            raise ValueError(f"resource name {name!r} is too long")
        if isinstance(value, str):
            data = value.encode("utf-8")
            data += b"" if data.endswith(b"\0") else b"\0"  # the engine reads C strings
            items.append((name, 3, (len(data),), data))
            continue
        arr = np.asarray(value)
        if arr.dtype.kind in "bi" and arr.dtype != np.float64:
            arr = np.ascontiguousarray(arr, dtype="<i8")
            kind = 2
        else:
            arr = np.ascontiguousarray(arr, dtype="<f8")
            kind = 1
        if arr.ndim > 4:
            raise ValueError(f"resource {name!r} has more than 4 dimensions")
        items.append((name, kind, arr.shape, arr.tobytes()))
    head = len(MAGIC) + 8 + _ENTRY.size * len(items)
    offset = (head + 7) // 8 * 8
    directory, blobs = [], []
    for name, kind, shape, data in items:
        shape4 = tuple(shape) + (1,) * (4 - len(shape))
        directory.append(_ENTRY.pack(name.encode(), kind, len(shape), *shape4, offset))
        pad = (-len(data)) % 8
        blobs.append(data + b"\0" * pad)
        offset += len(data) + pad
    body = MAGIC + struct.pack("<Q", len(items)) + b"".join(directory)
    body += b"\0" * ((-len(body)) % 8) + b"".join(blobs)
    return body + struct.pack("<Q", checksum(body))


def standalone_variables(interface: dict) -> list[dict]:
    """The standalone FMU's variables: the Python FMU's inputs and outputs (its
    parameters choose a built-in irregularity, which needs Python), in value-reference
    order, inputs first."""
    kept = [dict(v) for v in interface["variables"] if v["name"] not in PYTHON_ONLY]
    inputs = [v for v in kept if v["causality"] == "input"]
    outputs = [v for v in kept if v["causality"] == "output"]
    if [v["name"] for v in inputs] != list(INPUT_CODES):
        raise ValueError(f"the bridge FMU's inputs changed: {[v['name'] for v in inputs]}")
    return inputs + outputs


def variable_table(variables: list[dict]) -> np.ndarray:
    """(n, 4) int64: the engine's code of each variable and up to three indices."""
    rows = []
    for v in variables:
        if v["causality"] == "input":
            rows.append([INPUT_CODES[v["name"]], 0, 0, 0])
            continue
        key = list(v["key"])
        idx = [int(k) for k in key[1:]] + [0] * (4 - len(key))
        rows.append([OUTPUT_CODES[key[0]], *idx[:3]])
    return np.array(rows, dtype=np.int64)


def model_resources(prep, variables: list[dict], *, guid: str, model_identifier: str) -> bytes:
    """``model.vbires`` of a prepared fast-model stepper with an external irregularity
    (``prep``: ``vbi_core.model.prepare(..., external_irregularity=True)``)."""
    return pack({"guid": guid, **model_entries(prep, variables, model_identifier=model_identifier)})


def model_entries(prep, variables: list[dict], *, model_identifier: str) -> dict[str, object]:
    """Every entry of ``model.vbires`` but the guid (which names the others: ``build.py``)."""
    st = prep.stepper
    lay = st.layout
    br = st.bridge
    meta = prep.meta
    ct = st.contact
    n_c, n_w = lay.n_cars, lay.n_wheelsets
    e: dict[str, object] = {}
    e["model_identifier"] = model_identifier
    e["var_names"] = "\0".join(v["name"] for v in variables) + "\0"
    e["var_code"] = variable_table(variables)
    e["var_start"] = np.array([float(v["start"]) for v in variables])
    e["dims"] = np.array([n_c, n_w, lay.n_free, br.n_modes, len(br.stations), int(ct is not None),
                          st.refresh_steps, _leading_wheelset(lay)], dtype=np.int64)
    scalars = {"dt_s": float(st.dt_s), "start_position_m": float(st.position_m),
               "half_gauge_m": st.half_gauge_m, "r0_m": st.r0_m,
               "bridge_start_m": br.start_m, "bridge_length_m": br.length_m,
               "track_eccentricity_m": br.track_eccentricity_m,
               "lateral_lever_m": br.rail_height_m + st.r0_m, "mode_dx_m": MODE_TABLE_DX_M}
    scalars.update(speed_floor_m_s=CREEP_SPEED_FLOOR_M_S, divergence_limit=DIVERGENCE_LIMIT,
                   speed_rebuild_tolerance=SPEED_REBUILD_TOLERANCE)
    for k, x in scalars.items():
        e[k] = np.array([x])
    e["offsets"] = lay.wheelset_offsets_m
    e["fe_x"] = br.x_m
    e["fe_vertical"], e["fe_lateral"], e["fe_torsion"] = br.vertical, br.lateral, br.torsion
    # the engine makes its own mode tables from the FE shapes, in the bridge's order of the modes: every modal
    # entry in that order (the stepper holds its modes in its own, Stepper.mode_order)
    sv, sl = station_shapes(br)
    e["station_vertical"] = sv.reshape(len(br.stations), br.n_modes)
    e["station_lateral"] = sl.reshape(len(br.stations), br.n_modes)
    e["mass_e"], e["damping_e"], e["stiffness_e"], e["load_e"] = (lay.mass_e, lay.damping_e, lay.stiffness_e,
                                                                  lay.load_e)
    e["free_valid"] = lay.free_valid.astype(float)
    e["omega"], e["zeta"] = np.asarray(br.omega_rad_s, float), np.asarray(br.damping_ratio, float)
    e["carbody_slot"] = st.carbody_slots[:, :2].astype(np.int64)
    e["ws_valid"] = lay.wheelset_valid.astype(float)
    e["state0"] = np.hstack([st.buffers.state[:, : lay.n_cars * lay.n_free], st.bridge_state])
    valid = np.asarray(meta.wheelset_valid, bool)
    contact = valid & np.asarray(lay.lateral_contact, bool)
    dofs = valid & np.asarray(meta.car_has_dofs, bool)[:, None]
    # the Python FMU engine's peak masks and static loads (fmu/engine.py BridgeEngine.start)
    unload = np.repeat(dofs[:, :, None], 2, axis=2)
    e["derail_mask"] = np.repeat(contact[:, :, None], 2, axis=2).astype(float)
    e["unload_mask"] = unload.astype(float)
    e["p0_engine"] = np.where(unload, np.nan_to_num(meta.static_wheel_load_N, nan=1.0), 1.0)
    if ct is not None:
        lin, par = ct.linearised, ct.params
        e["contact_mask"] = ct.mask.astype(float)
        for name, arr in (("f11", par.f11_N), ("f12", par.f12_N_m), ("f22", par.f22_N_m2), ("f33", par.f33_N),
                          ("static_load", par.static_load_N)):
            e[name] = np.asarray(arr, float).reshape(n_c, n_w)
        for name, x in (("a_m", par.a_m), ("delta0_rad", par.delta0_rad), ("g1", lin.g1), ("h1", lin.h1),
                        ("dr1", lin.dr1), ("roll1", lin.roll1), ("y_limit_m", lin.y_limit_m),
                        ("rem_y0_m", lin.y0_m), ("rem_inv_dy", lin.inv_dy)):
            e[name] = np.array([float(x)])
        e["rem_base"], e["rem_diff"] = lin.base, lin.diff
        e["rem_coef"] = ct.remainder_coef.reshape(n_c * n_w, 6)
        e["speed_coef"] = ct.speed_coef.reshape(n_c * n_w, 4)
        base, diff, inv_dy, offset, tmax = ct.table.interpolation_arrays()
        e["geo_base"], e["geo_diff"] = base, diff
        for name, x in (("geo_inv_dy", inv_dy), ("geo_offset", offset), ("geo_tmax", tmax)):
            e[name] = np.array([float(x)])
    return e


def _leading_wheelset(lay) -> int:
    valid = np.asarray(lay.wheelset_valid[0])
    return int(np.argmax(np.where(valid, lay.wheelset_offsets_m[0], -np.inf)))
