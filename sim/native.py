"""MuJoCo's C ``mj_step`` and ``mj_forward``, callable from numba-compiled loops.

A controller that steps many robots substep by substep spends most of its time in Python between
the physics calls (the state read back, the force law, the controls written, the call itself).
Compiled, the loop needs MuJoCo's own functions and the buffers of each robot's ``MjData``:
``addresses(model, data)`` gives their addresses (stable for the life of the objects, which the
caller keeps), ``doubles`` turns one back into an array inside the compiled code, and
``call(STEP, model, data)`` runs the library's ``mj_step``, the very function the Python bindings
call, so a compiled loop moves each robot exactly as ``mujoco.mj_step`` does.
"""

from __future__ import annotations

import ctypes
from pathlib import Path

import mujoco
import numba
import numpy as np
from llvmlite import ir
from numba import types
from numba.core import cgutils
from numba.extending import intrinsic


def _library() -> ctypes.CDLL:
    """The MuJoCo shared library the ``mujoco`` package loaded (it ships one beside itself)."""
    found = sorted(Path(mujoco.__file__).parent.glob("libmujoco.so*"))
    if not found:
        raise ImportError(f"no libmujoco.so* beside {mujoco.__file__}: the compiled physics needs it")
    return ctypes.CDLL(str(found[0]))


_MUJOCO = _library()
# the functions' addresses, passed to compiled code at run time (a constant address would keep numba
# from caching the compiled loop across processes)
STEP = ctypes.cast(_MUJOCO.mj_step, ctypes.c_void_p).value
FORWARD = ctypes.cast(_MUJOCO.mj_forward, ctypes.c_void_p).value


def addresses(model: mujoco.MjModel, data: mujoco.MjData, *fields: str) -> list[int]:
    """[model, data, data.<field>...]: the addresses of the structs and of the named float64
    buffers of ``data`` (qpos, qvel, ctrl, ...)."""
    buffers = [getattr(data, name) for name in fields]
    for name, buffer in zip(fields, buffers, strict=True):
        if buffer.dtype != np.float64 or not buffer.flags.c_contiguous:
            raise TypeError(f"MjData.{name} is {buffer.dtype}, not a contiguous float64 buffer")
    return [model._address, data._address, *(buffer.ctypes.data for buffer in buffers)]


@intrinsic
def call(typingctx, function, model, data):
    """``function(model, data)`` for a MuJoCo function of that form (``STEP``, ``FORWARD``), all
    three given by address, inside compiled code."""

    def codegen(context, builder, signature, args):
        kind = ir.FunctionType(ir.VoidType(), [cgutils.voidptr_t, cgutils.voidptr_t])
        target = builder.inttoptr(args[0], kind.as_pointer())
        builder.call(
            target,
            [builder.inttoptr(args[1], cgutils.voidptr_t), builder.inttoptr(args[2], cgutils.voidptr_t)],
        )
        return context.get_dummy_value()

    return types.none(types.intp, types.intp, types.intp), codegen


@intrinsic
def _float64_pointer(typingctx, address):
    def codegen(context, builder, signature, args):
        return builder.inttoptr(args[0], context.get_value_type(types.CPointer(types.float64)))

    return types.CPointer(types.float64)(types.intp), codegen


@numba.njit(inline="always")
def doubles(address: int, size: int) -> np.ndarray:
    """The (size,) float64 array at ``address`` (a buffer of ``addresses``), inside compiled code."""
    return numba.carray(_float64_pointer(address), size)
