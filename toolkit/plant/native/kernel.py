"""The plant's compiled physics: saturation, the disturbance scaling and Pinocchio's ``aba``.

Compiled code (the simulator's native block, the benchmark's floor) calls
:func:`accelerate` with the numbers of a :class:`~toolkit.plant.native.NativeDynamics`
handle; ``aba`` is the shim's C function, called through its address
(:func:`call_aba`), so these kernels stay cacheable on disk: the address and the model
handle are plain integers at run time.
"""

from __future__ import annotations

import numpy as np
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


@njit(cache=True)
def rk4_hold(address, handle, q, v, tau, h, a, s, q_out, v_out):
    """One RK4 step of the shim's ``aba`` under a held torque, in place of
    :func:`toolkit.plant.hold.rk4_hold_step`, term for term in its order (no
    reassociation, no fused multiply-add): the same bits.

    Args:
        address, handle: The shim's ``aba`` and the model handle.
        q, v: State [rad], [rad/s]. Shape (nv,).
        tau: The held torque as ``aba`` takes it [N·m]. Shape (nv,).
        h: The step [s].
        a: Scratch, the four stages' accelerations. Shape (4, nv).
        s: Scratch, the stage states ``q_s, v2, v3, v4``. Shape (4, nv).
        q_out, v_out: Out: the state after the step. Shape (nv,).

    Returns:
        0, or the shim's nonzero code when Pinocchio failed.
    """
    nv = q.shape[0]
    half = 0.5 * h
    qs, v2, v3, v4 = s[0], s[1], s[2], s[3]
    code = call_aba(address, handle, q, v, tau, a[0])
    for c in range(nv):
        v2[c] = v[c] + half * a[0, c]
        qs[c] = q[c] + half * v[c]
    code |= call_aba(address, handle, qs, v2, tau, a[1])
    for c in range(nv):
        v3[c] = v[c] + half * a[1, c]
        qs[c] = q[c] + half * v2[c]
    code |= call_aba(address, handle, qs, v3, tau, a[2])
    for c in range(nv):
        v4[c] = v[c] + h * a[2, c]
        qs[c] = q[c] + h * v3[c]
    code |= call_aba(address, handle, qs, v4, tau, a[3])
    sixth = h / 6.0
    for c in range(nv):
        q_out[c] = q[c] + sixth * (((v[c] + 2 * v2[c]) + 2 * v3[c]) + v4[c])
        v_out[c] = v[c] + sixth * (((a[0, c] + 2 * a[1, c]) + 2 * a[2, c]) + a[3, c])
    return code


def load_rk4_hold(native) -> None:
    """Call :func:`rk4_hold` once on zeros for ``native``'s team
    (a :class:`~toolkit.plant.native.NativeDynamics`), so that numba loads (or
    compiles) it now, before a clock starts, and not in the first step."""
    nv = int(np.asarray(native.effort).size)
    z = np.zeros(nv)
    rk4_hold(native.aba, native.handle, z, z, z, 0.0, np.zeros((4, nv)), np.zeros((4, nv)),
             np.zeros(nv), np.zeros(nv))  # fmt: skip
