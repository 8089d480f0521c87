"""The MuJoCo peer: the same team in MuJoCo, the law per arm, compiled once per step, or
compiled at every stage of the toolkit's own RK4 around ``mj_forward``.

The model is written on the plant side (:mod:`toolkit.plant.mjcf`) and compiled
here; MuJoCo is the optional ``bench`` extra, imported only inside the functions
that need it (:func:`mujoco_available` says whether it is installed).
"""

from __future__ import annotations

import time
from typing import Any

import numpy as np

from toolkit.bench.naive import ArmLaw, SteppedObserver, arms_of
from toolkit.bench.rows import Outcome
from toolkit.urdf_gen import TABLE2

MUJOCO_HINT = 'skipped: mujoco is not installed (in a checkout: pip install -e ".[bench]")'
"""What a MuJoCo row says when the optional ``bench`` extra is missing."""


def mujoco_available() -> bool:
    """True when the ``bench`` extra (MuJoCo) is installed."""
    try:
        import mujoco  # noqa: F401
    except ImportError:
        return False
    return True


def mujoco_model(loop) -> tuple[Any, str]:
    """MuJoCo model of a closed loop's team, and how it was built.

    Table-2 arms (built-in ``follower_k`` names) are written from their
    :class:`~toolkit.urdf_gen.ArmParameters`; any other team from the merged
    Pinocchio model's inertias (:func:`toolkit.plant.mjcf.team_mjcf`).

    Returns:
        ``(MjModel, source)`` where source is ``"ArmParameters"`` or ``"pinocchio inertias"``.

    Raises:
        RuntimeError: if MuJoCo's joint order or integrator is not the team's.
    """
    import mujoco

    from toolkit.plant.mjcf import team_mjcf

    sc, plant = loop.scenario, loop.team.plant
    builtin = {f"follower_{k + 1}": p for k, p in enumerate(TABLE2)}
    arms = None
    if all(f.kind == "robot" and f.source in builtin for f in sc.followers):
        arms = [builtin[f.source] for f in sc.followers]
    xml, how = team_mjcf(plant, sc.sim.step, arms)
    m = mujoco.MjModel.from_xml_string(xml)
    for c in range(plant.nv):
        jid = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_JOINT, f"j{c}")
        if m.jnt_dofadr[jid] != c or m.jnt_qposadr[jid] != c:
            raise RuntimeError(f"MuJoCo joint order differs from the team's at joint {c}")
    if m.opt.integrator != mujoco.mjtIntegrator.mjINT_RK4:
        raise RuntimeError("MuJoCo model is not on RK4")
    return m, how


def mujoco_model_error(loop, mj_model, samples: int = 20, seed: int = 0) -> float:
    """Worst relative difference of MuJoCo's ``qacc`` and Pinocchio's ``aba`` at random states.

    Args:
        loop: The closed loop (its merged team model is the reference).
        mj_model: The MuJoCo model.
        samples: Random states (q in ±π, q' in ±2, τ in ±20).
        seed: Random seed.

    Returns:
        ``max |qacc_mj - aba| / max(1, |aba|)`` over states and joints.
    """
    import mujoco

    aba, model, data, _ = loop.team.plant.forward_dynamics_call()
    d = mujoco.MjData(mj_model)
    rng = np.random.default_rng(seed)
    nv = loop.team.plant.nv
    worst = 0.0
    for _ in range(samples):
        q, qd, tau = (
            rng.uniform(-np.pi, np.pi, nv),
            rng.uniform(-2, 2, nv),
            rng.uniform(-20, 20, nv),
        )
        d.qpos[:], d.qvel[:], d.ctrl[:] = q, qd, tau
        mujoco.mj_forward(mj_model, d)
        ref = np.array(aba(model, data, q, qd, tau))
        worst = max(worst, float(np.max(np.abs(d.qacc - ref) / np.maximum(1.0, np.abs(ref)))))
    return worst


def run_mujoco_per_arm(loop, mj_model, n_steps: int) -> Outcome:
    """MuJoCo RK4 with the law's kernel called from Python once per arm per step.

    The observer is stepped in numpy once per step; the controller is sampled at
    the step start, its torque held over MuJoCo's RK4 step and its state
    advanced by explicit Euler.
    """
    import mujoco

    sc, plant = loop.scenario, loop.team.plant
    h = sc.sim.step
    scale = plant.forward_dynamics_call()[3]
    effort = np.asarray(plant.effort_limit, dtype=float)
    d = mujoco.MjData(mj_model)
    d.qpos[:] = np.concatenate([f.q0 for f in sc.followers])
    d.qvel[:] = np.concatenate([f.qd0 for f in sc.followers])
    arms = arms_of(loop)
    laws = [ArmLaw(a) for a in arms]
    W = [np.zeros(a.law.n_state) for a in arms]
    observer = SteppedObserver(loop)
    tau = np.zeros(plant.nv)
    step = mujoco.mj_step
    t0 = time.perf_counter()
    for k in range(n_steps):
        t = k * h
        est = observer.step(k, False)[0]
        q, qd = d.qpos, d.qvel
        for a, law, Wa in zip(arms, laws, W, strict=True):
            out, dW = law(t, est, q[a.joints], qd[a.joints], Wa)
            tau[a.joints] = out
            Wa += h * dW
        d.ctrl[:] = np.clip(tau, -effort, effort) * scale
        step(mj_model, d)
    wall = time.perf_counter() - t0
    return Outcome(wall, n_steps, np.array(d.qpos))


def run_mujoco_compiled(loop, mj_model, n_steps: int) -> Outcome:
    """MuJoCo RK4 with the toolkit's compiled laws, sampled once per step.

    References and envelopes come from the toolkit's block observer
    (:class:`~toolkit.sim.stream.ReferenceStream`), the laws from one
    :func:`toolkit.sim.kernels.evaluate_at`
    call per step on the toolkit's work array.
    """
    import mujoco

    from toolkit.sim import controllers, kernels
    from toolkit.sim.stream import ReferenceStream

    sc, plant = loop.scenario, loop.team.plant
    h = sc.sim.step
    scale = plant.forward_dynamics_call()[3]
    effort = np.asarray(plant.effort_limit, dtype=float)
    packed = controllers.pack(
        loop.law,
        loop.follower_laws,
        loop.team.offsets,
        loop.team.input_offsets,
        effort=effort,
        h=h,
        scale=scale,
        max_saturation=np.inf,
    )
    buf = kernels.StageBuffers(packed)
    work, ipar = buf.work, buf.iparams
    nv, w = plant.nv, packed.work
    tau = work[w.tau_cmd : w.tau_cmd + nv]
    W = work[w.xs + 2 * nv : w.xs + packed.m]
    dW = work[w.k + 2 * nv : w.k + packed.m]
    d = mujoco.MjData(mj_model)
    d.qpos[:] = np.concatenate([f.q0 for f in sc.followers])
    d.qvel[:] = np.concatenate([f.qd0 for f in sc.followers])
    q, qd, ctrl = d.qpos, d.qvel, d.ctrl
    qs, qds = buf.qs, buf.qds
    evaluate = kernels.evaluate_at
    step = mujoco.mj_step
    stream = ReferenceStream(loop)
    done = 0
    t0 = time.perf_counter()
    while done < n_steps:
        k0, B, RE, _, _ = stream.next_block(n_steps)
        for j in range(B):
            qs[:] = q
            qds[:] = qd
            code = evaluate((k0 + j) * h, work, ipar, RE[2 * j])
            if code >= 0:
                raise RuntimeError(f"MuJoCo run: joint {code} reached its barrier")
            np.clip(tau, -effort, effort, out=ctrl)
            np.multiply(ctrl, scale, out=ctrl)
            W += h * dW
            step(mj_model, d)
        done += B
    wall = time.perf_counter() - t0
    return Outcome(wall, n_steps, np.array(d.qpos))


def run_mujoco_stages(loop, mj_model, n_steps: int) -> Outcome:
    """MuJoCo's dynamics inside the toolkit's own RK4, the compiled law at every stage.

    The work of the ``toolkit`` row with MuJoCo in place of Pinocchio: each step calls
    ``mj_forward`` at the four RK4 stages (``qacc`` at the stage's ``q``, ``q'`` and
    torque) between the toolkit's compiled stage kernels, which evaluate the laws
    there, combine the stages, integrate the laws' state and record, as the Python
    ``aba`` path does. Its final ``q`` matches the toolkit's to the two models'
    round-off.
    """
    import mujoco

    from toolkit.interrupts import Interrupts
    from toolkit.sim import kernels
    from toolkit.sim.stepping import prepare

    st = prepare(loop, Interrupts())
    buf = st.buf
    work, ipar, rec = buf.work, buf.iparams, st.rec
    Xq, Xqd, Xsq, Xsqd, tau = buf.q, buf.qd, buf.qs, buf.qds, buf.tau_aba
    d = mujoco.MjData(mj_model)
    forward = mujoco.mj_forward
    qpos, qvel, ctrl, qacc = d.qpos, d.qvel, d.ctrl, d.qacc

    def acceleration(q, qd):
        qpos[:] = q
        qvel[:] = qd
        ctrl[:] = tau  # the stage's saturated torque, already scaled
        forward(mj_model, d)
        return qacc

    stage, stage_mid = kernels.stage, kernels.stage_mid
    COMBINE, STAGE2, STAGE3, STAGE4 = (kernels.COMBINE, kernels.STAGE2, kernels.STAGE3,
                                       kernels.STAGE4)  # fmt: skip
    every, done = st.every, 0
    k0, B, RE, _, _ = st.stream.next_block(n_steps)
    if stage(kernels.START, work, ipar, tau, RE, 0, rec, 0) != kernels.OK:
        raise RuntimeError("MuJoCo run: the first stage failed")
    stage_mid(STAGE2, work.copy(), ipar, np.zeros_like(Xq), RE, 1)  # loaded before timing
    t0 = time.perf_counter()
    while True:
        for j in range(B):
            s, k = 2 * j, k0 + j
            codes = (
                stage_mid(STAGE2, work, ipar, acceleration(Xq, Xqd), RE, s + 1),
                stage_mid(STAGE3, work, ipar, acceleration(Xsq, Xsqd), RE, s + 1),
                stage_mid(STAGE4, work, ipar, acceleration(Xsq, Xsqd), RE, s + 2),
            )
            row = (k + 1) // every if (k + 1) % every == 0 else -1
            codes += (stage(COMBINE, work, ipar, acceleration(Xsq, Xsqd), RE, s + 2, rec, row),)
            bad = [c for c in codes if c != kernels.OK]
            if bad:
                raise RuntimeError(f"MuJoCo run: step {k} ended with code {bad[0]}")
        done += B
        if done >= n_steps or B == 0:
            break
        k0, B, RE, _, _ = st.stream.next_block(n_steps)
    wall = time.perf_counter() - t0
    return Outcome(wall, done, np.array(Xq))


def run_mujoco_floor(loop, mj_model, n_steps: int) -> Outcome:
    """``n_steps`` bare ``mj_step`` calls (zero torque)."""
    import mujoco

    d = mujoco.MjData(mj_model)
    d.qpos[:] = np.concatenate([f.q0 for f in loop.scenario.followers])
    step = mujoco.mj_step
    t0 = time.perf_counter()
    for _ in range(n_steps):
        step(mj_model, d)
    return Outcome(time.perf_counter() - t0, n_steps, None)
