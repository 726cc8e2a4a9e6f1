"""The fast model's step buffers are described once (vbi_core.step_state) and every
user of them — the C kernel's context, its ctypes mirror, the recorder, the saved
state — follows that one description."""

from __future__ import annotations

import ctypes
import re
from pathlib import Path

import numpy as np
import pytest

from vbi_core import ckernel
from vbi_core.model import prepare
from vbi_core.scenario import load_scenario
from vbi_core.step_state import FIELDS, RECORDED, SCALARS

KERNEL_C = Path(ckernel.__file__).with_name("_kernel.c")


def _c_struct_fields() -> list[tuple[str, str]]:
    """(name, kind) of every member of ``vbi_ctx`` in _kernel.c, in order; kind is
    'double', 'long', 'double*' or 'long*'."""
    src = KERNEL_C.read_text()
    body = re.search(r"typedef struct \{(.*?)\} vbi_ctx;", src, re.S).group(1)
    body = re.sub(r"/\*.*?\*/", "", body, flags=re.S)
    out = []
    for decl in body.split(";"):
        decl = decl.strip()
        if not decl:
            continue
        base, rest = decl.split(None, 1)
        for item in rest.split(","):
            item = item.strip()
            out.append((item.lstrip("*").strip(), base + ("*" if item.startswith("*") else "")))
    return out


_CTYPE = {"double": ctypes.c_double, "long": ctypes.c_long, "double*": ckernel._DP, "long*": ckernel._LP}


def test_the_ctypes_context_mirrors_the_c_struct_member_by_member():
    c_fields = _c_struct_fields()
    py_fields = ckernel._Ctx._fields_
    assert [n for n, _ in c_fields] == [n for n, _ in py_fields]
    for (name, kind), (_, ctype) in zip(c_fields, py_fields):
        assert ctype is _CTYPE[kind], name


def test_every_step_buffer_is_a_kernel_pointer_of_its_type_and_recorded_ones_have_capture_rows():
    kinds = dict(_c_struct_fields())
    for f in FIELDS:
        assert kinds[f.name] == ("long*" if f.dtype == "long" else "double*"), f.name
    for f in RECORDED:
        assert kinds[f"rec_{f.name}"] == "double*", f.name
    # the capture, and the batch's capture from its panels, copy exactly the recorded fields
    for fn in (r"void vbi_capture", r"static void batch_capture"):
        capture = re.search(fn + r"\(.*?\{(.*?)\n\}", KERNEL_C.read_text(), re.S).group(1)
        # (rec_index, rec_n: the state columns kept, not a field)
        assert set(re.findall(r"->rec_(\w+)", capture)) - {"index", "n"} == {f.name for f in RECORDED}, fn


@pytest.fixture(scope="module")
def stepper():
    return prepare(load_scenario("train-simple-span").with_overrides(duration_s=0.05)).stepper


def test_the_kernel_points_at_the_described_buffers(stepper):
    if stepper.kernel != "c":
        pytest.skip("no compiled kernel on this machine")
    ctx = stepper._kernel.ctx
    for f in FIELDS:
        arr = getattr(stepper.buffers, f.name)
        assert ctypes.cast(getattr(ctx, f.name), ctypes.c_void_p).value == arr.ctypes.data, f.name
        assert arr.dtype == f.numpy_dtype() and arr.flags.c_contiguous


def test_saved_state_holds_every_evolving_field_and_restores_them(stepper):
    saved = stepper.get_state()
    assert set(saved["buffers"]) == {f.name for f in FIELDS if f.evolves}
    assert set(SCALARS) <= set(saved)
    for _ in range(20):
        stepper.step(1e-3, 27.0)
    after = {f.name: getattr(stepper.buffers, f.name).copy() for f in FIELDS if f.evolves}
    stepper.set_state(saved)
    for name, arr in saved["buffers"].items():
        np.testing.assert_array_equal(getattr(stepper.buffers, name), arr)
    for _ in range(20):
        stepper.step(1e-3, 27.0)
    for name, arr in after.items():
        np.testing.assert_array_equal(getattr(stepper.buffers, name), arr, err_msg=name)


def test_the_recorder_and_the_binding_read_no_private_stepper_attributes():
    for module in ("record.py", "ckernel.py"):
        text = (KERNEL_C.parent / module).read_text()
        assert not re.findall(r"\b(?:st|stepper|self\.st)\._[a-z]", text), module
