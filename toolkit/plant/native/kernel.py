"""The plant's compiled physics: saturation, the disturbance scaling and Pinocchio's ``aba``.

Compiled code (the simulator's native block, the benchmark's floor) calls
:func:`accelerate` with the numbers of a :class:`~toolkit.plant.native.NativeDynamics`
handle; ``aba`` is the shim's C function, called through its address
(:func:`call_aba`), so these kernels stay cacheable on disk: the address and the model
handle are plain integers at run time.
"""

from __future__ import annotations

from llvmlite import ir
from numba import njit, types
from numba.extending import intrinsic
from numba.np.arrayobj import make_array


@intrinsic
def call_aba(typingctx, address, handle, q, qd, tau, out):
    """``elteam_aba(handle, q, qd, tau, out)`` of the shim at ``address``; returns its code.

    ``q, qd, tau, out`` are C-contiguous float64 arrays of the handle's nv entries.
    """
    arrays = (q, qd, tau, out)
    if not (isinstance(address, types.Integer) and isinstance(handle, types.Integer)):
        return None
    for a in arrays:
        if not (isinstance(a, types.Array) and a.dtype == types.float64 and a.layout == "C"):
            return None

    def codegen(context, builder, sig, args):
        i8p = ir.IntType(8).as_pointer()
        dp = ir.DoubleType().as_pointer()
        fnty = ir.FunctionType(ir.IntType(32), [i8p, dp, dp, dp, dp])
        fn = builder.inttoptr(args[0], fnty.as_pointer())
        h = builder.inttoptr(args[1], i8p)
        ptrs = [
            builder.bitcast(make_array(t)(context, builder, v).data, dp)
            for t, v in zip(sig.args[2:], args[2:], strict=True)
        ]
        return builder.call(fn, [h, *ptrs])

    return types.int32(address, handle, q, qd, tau, out), codegen


@njit(cache=True)
def accelerate(address, handle, effort, scale, q, qd, tau_cmd, tau_applied, tau_plant, qdd):
    """The plant's response to a torque command: saturate, disturb, forward dynamics.

    ``tau_applied = clip(tau_cmd, -effort, effort)``, ``tau_plant = scale tau_applied``
    (``scale = 1 / (1 - f)``: the disturbed plant, see :class:`~toolkit.plant.TeamPlant`)
    and ``qdd = aba(q, qd, tau_plant)``.

    Args:
        address, handle: The shim's ``aba`` and the model handle.
        effort: Effort limits [N·m]. Shape (nv,).
        scale: Torque scale ``1 / (1 - f)``.
        q, qd: State [rad], [rad/s]. Shape (nv,).
        tau_cmd: The laws' command [N·m]. Shape (nv,).
        tau_applied: Out: the saturated torque [N·m]. Shape (nv,).
        tau_plant: Out: the torque ``aba`` sees [N·m]. Shape (nv,).
        qdd: Out: accelerations [rad/s²]. Shape (nv,).

    Returns:
        0, or the shim's nonzero code when Pinocchio failed.
    """
    for c in range(q.shape[0]):
        t = tau_cmd[c]
        e = effort[c]
        t = e if t > e else (-e if t < -e else t)
        tau_applied[c] = t
        tau_plant[c] = t * scale
    return call_aba(address, handle, q, qd, tau_plant, qdd)


@njit(cache=True)
def aba_floor(address, handle, q, qd, tau, qdd, n_steps):
    """``4 n_steps`` bare ``aba`` calls in a compiled loop (the benchmark's native floor).

    Returns:
        The number of calls that failed (0).
    """
    bad = 0
    for _ in range(n_steps):
        bad += call_aba(address, handle, q, qd, tau, qdd) != 0
        bad += call_aba(address, handle, q, qd, tau, qdd) != 0
        bad += call_aba(address, handle, q, qd, tau, qdd) != 0
        bad += call_aba(address, handle, q, qd, tau, qdd) != 0
    return bad
