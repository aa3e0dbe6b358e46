"""Calls from numba-compiled code into the extension's C entry points (``pdrbf_pin._native``).

The compiled loop (:mod:`pdrbf_pin.engine.compiled`) receives the entry points' addresses
(``_native.ENTRY_POINTS``) and the objects' addresses (``PlantBatch.address``,
``ModelBatch.address``) as integers, so that nothing process-specific is baked into numba's
on-disk cache. Each intrinsic below casts its address to the C signature of the entry point in
``_native.cpp`` and calls it; arrays are passed as data pointers of row views.

Every call names the caller's *slot*: the index of the chunk of runs its thread owns
(:func:`pdrbf_pin.engine.compiled.chunks`). An object keeps its Pinocchio ``Data`` and
scratch per slot, not per row, so that its memory does not grow with the batch; two threads
never share a slot.
"""

from __future__ import annotations

from typing import Any

from llvmlite import ir  # type: ignore[import-untyped]
from numba import types
from numba.core import cgutils
from numba.core.errors import TypingError
from numba.extending import intrinsic

_DOUBLE = ir.DoubleType()
_INT64 = ir.IntType(64)
_POINTER = ir.IntType(8).as_pointer()
_DOUBLE_POINTER = _DOUBLE.as_pointer()


def _contiguous_float64(**arrays: Any) -> None:
    """Refuse, at compile time, an argument that is not a C-contiguous float64 array: only its
    data pointer reaches the C entry point, which reads it as ``double*`` of that extent."""
    for name, array in arrays.items():
        if not (
            isinstance(array, types.Array) and array.dtype == types.float64 and array.layout == "C"
        ):
            raise TypingError(f"{name}: expected a C-contiguous float64 array, got {array}")


def _data(context: Any, builder: Any, array_type: Any, value: Any) -> Any:
    """The data pointer (double*) of a numba array value."""
    array = cgutils.create_struct_proxy(array_type)(context, builder, value=value)
    return builder.bitcast(array.data, _DOUBLE_POINTER)


def _plant_step_row(
    typingctx: Any,
    function: Any,
    plant: Any,
    row: Any,
    slot: Any,
    q: Any,
    v: Any,
    tau: Any,
    disturbance: Any,
    use_disturbance: Any,
    h: Any,
    substeps: Any,
    first_step: Any,
    integrator: Any,
    applied: Any,
    use_applied: Any,
) -> Any:
    """``pdrbf_plant_step_row``: q, v (n,) of row ``row`` advanced in place by ``substeps``
    plant steps on the caller's ``slot``, the run's sub-steps ``first_step`` … (the springs'
    windows); returns the speed (max |q̇|, +inf when not finite). ``disturbance``
    (substeps, n) and ``applied`` (n,) are passed only when their flag is true (else a null
    pointer)."""
    _contiguous_float64(q=q, v=v, tau=tau, disturbance=disturbance, applied=applied)
    signature = types.float64(
        types.int64,
        types.int64,
        types.int64,
        types.int64,
        q,
        v,
        tau,
        disturbance,
        types.boolean,
        types.float64,
        types.int64,
        types.int64,
        types.int64,
        applied,
        types.boolean,
    )

    def codegen(context: Any, builder: Any, sig: Any, args: Any) -> Any:
        (address, plant_address, row_index, slot_index, q_v, v_v, tau_v, dist_v) = args[:8]
        dist_on, h_v, substeps_v, first_v, integrator_v, applied_v, applied_on = args[8:]
        arrays = sig.args
        null = ir.Constant(_DOUBLE_POINTER, None)
        dist_pointer = builder.select(dist_on, _data(context, builder, arrays[7], dist_v), null)
        applied_pointer = builder.select(
            applied_on, _data(context, builder, arrays[13], applied_v), null
        )
        function_type = ir.FunctionType(
            _DOUBLE,
            [
                _POINTER,
                _INT64,
                _INT64,
                _DOUBLE_POINTER,
                _DOUBLE_POINTER,
                _DOUBLE_POINTER,
                _DOUBLE_POINTER,
                _DOUBLE,
                _INT64,
                _INT64,
                _INT64,
                _DOUBLE_POINTER,
            ],
        )
        callee = builder.inttoptr(address, function_type.as_pointer())
        return builder.call(
            callee,
            [
                builder.inttoptr(plant_address, _POINTER),
                row_index,
                slot_index,
                _data(context, builder, arrays[4], q_v),
                _data(context, builder, arrays[5], v_v),
                _data(context, builder, arrays[6], tau_v),
                dist_pointer,
                h_v,
                substeps_v,
                first_v,
                integrator_v,
                applied_pointer,
            ],
        )

    return signature, codegen


def _plant_step_law_row(
    typingctx: Any,
    function: Any,
    plant: Any,
    row: Any,
    slot: Any,
    q: Any,
    v: Any,
    z: Any,
    work: Any,
    disturbance: Any,
    use_disturbance: Any,
    h: Any,
    substeps: Any,
    first_step: Any,
    integrator: Any,
    law: Any,
    context: Any,
) -> Any:
    """``pdrbf_plant_step_law_row``: q, v (n,) and a continuous-time law's state z (p,) of row
    ``row`` advanced in place on the caller's ``slot``, the law (the cfunc at address
    ``law``, given the data pointer of ``context``, an int64 array) evaluated at every
    stage; ``work`` (5p,) is its scratch.
    ``first_step``: as for :func:`_plant_step_row`. Returns the speed as
    :func:`_plant_step_row` (+inf also for a non-finite z)."""
    _contiguous_float64(q=q, v=v, z=z, work=work, disturbance=disturbance)
    if not (isinstance(context, types.Array) and context.dtype == types.int64):
        raise TypingError(f"context: expected an int64 array, got {context}")
    signature = types.float64(
        types.int64,
        types.int64,
        types.int64,
        types.int64,
        q,
        v,
        z,
        work,
        disturbance,
        types.boolean,
        types.float64,
        types.int64,
        types.int64,
        types.int64,
        types.int64,
        context,
    )

    def codegen(context_: Any, builder: Any, sig: Any, args: Any) -> Any:
        address, plant_address, row_index, slot_index, q_v, v_v, z_v, work_v = args[:8]
        dist_v, dist_on, h_v, substeps_v, first_v, integrator_v, law_address, frame_v = args[8:]
        arrays = sig.args
        null = ir.Constant(_DOUBLE_POINTER, None)
        dist_pointer = builder.select(dist_on, _data(context_, builder, arrays[8], dist_v), null)
        z_struct = cgutils.create_struct_proxy(arrays[6])(context_, builder, value=z_v)
        frame = cgutils.create_struct_proxy(arrays[15])(context_, builder, value=frame_v)
        function_type = ir.FunctionType(
            _DOUBLE,
            [
                _POINTER,
                _INT64,
                _INT64,
                _DOUBLE_POINTER,
                _DOUBLE_POINTER,
                _DOUBLE_POINTER,
                _INT64,
                _DOUBLE_POINTER,
                _DOUBLE_POINTER,
                _DOUBLE,
                _INT64,
                _INT64,
                _INT64,
                _POINTER,
                _POINTER,
            ],
        )
        callee = builder.inttoptr(address, function_type.as_pointer())
        return builder.call(
            callee,
            [
                builder.inttoptr(plant_address, _POINTER),
                row_index,
                slot_index,
                _data(context_, builder, arrays[4], q_v),
                _data(context_, builder, arrays[5], v_v),
                _data(context_, builder, arrays[6], z_v),
                z_struct.nitems,
                _data(context_, builder, arrays[7], work_v),
                dist_pointer,
                h_v,
                substeps_v,
                first_v,
                integrator_v,
                builder.inttoptr(law_address, _POINTER),
                builder.bitcast(frame.data, _POINTER),
            ],
        )

    return signature, codegen


def _float64_pointer(typingctx: Any, address: Any) -> Any:
    """The address (an int64) as a ``double*``, for ``numba.carray`` in a cfunc."""
    signature = types.CPointer(types.float64)(types.int64)

    def codegen(context: Any, builder: Any, sig: Any, args: Any) -> Any:
        return builder.inttoptr(args[0], _DOUBLE_POINTER)

    return signature, codegen


def _int64_pointer(typingctx: Any, address: Any) -> Any:
    """The address (an int64) as an ``int64_t*``, for ``numba.carray`` in a cfunc."""
    signature = types.CPointer(types.int64)(types.int64)

    def codegen(context: Any, builder: Any, sig: Any, args: Any) -> Any:
        return builder.inttoptr(args[0], _INT64.as_pointer())

    return signature, codegen


def _index_map(typingctx: Any, function: Any, owner: Any, index: Any, q: Any, out: Any) -> Any:
    """An entry point ``void(void* object, int64 index, const double* x, double* out)``:
    ``pdrbf_gravity_slot`` (out (n,) = Ĝ(q) of the nominal model, index: the caller's slot)
    or ``pdrbf_actuators_row`` (out (n,) = τ through a plant's actuators, index: the row)."""
    _contiguous_float64(q=q, out=out)
    signature = types.void(types.int64, types.int64, types.int64, q, out)

    def codegen(context: Any, builder: Any, sig: Any, args: Any) -> Any:
        address, owner_address, index_v, q_v, out_v = args
        function_type = ir.FunctionType(
            ir.VoidType(), [_POINTER, _INT64, _DOUBLE_POINTER, _DOUBLE_POINTER]
        )
        callee = builder.inttoptr(address, function_type.as_pointer())
        builder.call(
            callee,
            [
                builder.inttoptr(owner_address, _POINTER),
                index_v,
                _data(context, builder, sig.args[3], q_v),
                _data(context, builder, sig.args[4], out_v),
            ],
        )
        return context.get_dummy_value()

    return signature, codegen


def _state_slot(
    typingctx: Any, function: Any, model: Any, slot: Any, q: Any, v: Any, a: Any, out: Any
) -> Any:
    """An entry point of (q, v, a) of the nominal model, for the caller's ``slot``:
    ``pdrbf_inverse_dynamics_slot`` (out (n,) = RNEA(q, v, a)) or ``pdrbf_regressor_slot``
    (out (n·10n,) = Y(q, v, a))."""
    _contiguous_float64(q=q, v=v, a=a, out=out)
    signature = types.void(types.int64, types.int64, types.int64, q, v, a, out)

    def codegen(context: Any, builder: Any, sig: Any, args: Any) -> Any:
        address, model_address, slot_index, q_v, v_v, a_v, out_v = args
        function_type = ir.FunctionType(
            ir.VoidType(),
            [_POINTER, _INT64, _DOUBLE_POINTER, _DOUBLE_POINTER, _DOUBLE_POINTER, _DOUBLE_POINTER],
        )
        callee = builder.inttoptr(address, function_type.as_pointer())
        builder.call(
            callee,
            [
                builder.inttoptr(model_address, _POINTER),
                slot_index,
                *(
                    _data(context, builder, sig.args[i], value)
                    for i, value in zip(range(3, 7), (q_v, v_v, a_v, out_v), strict=True)
                ),
            ],
        )
        return context.get_dummy_value()

    return signature, codegen


#: The intrinsic (callable from numba only); see :func:`_plant_step_row`.
plant_step_row: Any = intrinsic(_plant_step_row)


#: The intrinsic (callable from numba only); see :func:`_plant_step_law_row`.
plant_step_law_row: Any = intrinsic(_plant_step_law_row)


#: The intrinsics (callable from numba only); see :func:`_float64_pointer`.
float64_pointer: Any = intrinsic(_float64_pointer)
int64_pointer: Any = intrinsic(_int64_pointer)


#: The intrinsics (callable from numba only); see :func:`_index_map`.
gravity_slot: Any = intrinsic(_index_map)
actuators_row: Any = gravity_slot


#: The intrinsic (callable from numba only); see :func:`_state_slot`.
state_slot: Any = intrinsic(_state_slot)
