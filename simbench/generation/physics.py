"""Physics playback: a MuJoCo simulation that tracks a scripted trajectory with a PD controller.

Kinematic playback (simbench.generation.motions.synthesize) is exact but ignores dynamics; physics playback
makes the body's motion physically consistent with gravity, floor contact, self-contact and joint
limits. Each substep applies, through qfrc_applied,

    tau = M(q) (qdd_ref + kp (q_ref - q) + kd (qd_ref - qd)) + qfrc_bias(q, qd) - qfrc_passive(q, qd)

a computed-torque PD law: with the mass matrix as gain the error dynamics are the same on every
DOF (kp in 1/s^2, kd in 1/s), gravity and Coriolis forces are compensated, and what remains of
the script's error comes from the contact and limit constraints. The root DOFs of a full body get
the same law: that is a "puppet" force (a real body has no actuator at its pelvis), accepted here
so the subject does not simply fall over; balance is therefore not simulated.

The reference is interpolated linearly between frames; its velocity and acceleration are the
frame-rate finite differences. Scenes choose physics with a flag; kinematic playback otherwise.
"""

from __future__ import annotations

import copy

import mujoco
import numpy as np


def reference_derivatives(qpos_ref: np.ndarray, fps: float) -> tuple[np.ndarray, np.ndarray]:
    """(velocity, acceleration) of a (T, n) trajectory at its frames: central differences inside,
    one-sided at the ends; units per second and per second squared."""
    q = np.asarray(qpos_ref, dtype=float)
    if q.shape[0] < 2:
        return np.zeros_like(q), np.zeros_like(q)
    vel = np.gradient(q, 1.0 / fps, axis=0)
    acc = np.gradient(vel, 1.0 / fps, axis=0)
    return vel, acc


def simulate(
    model: mujoco.MjModel,
    qpos_ref: np.ndarray,
    fps: float,
    *,
    kp: float = 900.0,
    kd: float = 60.0,
    substeps: int = 16,
) -> np.ndarray:
    """Simulated qpos (T, nq) at the frames of the (T, nq) reference `qpos_ref` (sampled at `fps`).

    `kp` (1/s^2) and `kd` (1/s) set the tracking error dynamics (default: 30 rad/s natural
    frequency, critically damped); `substeps` physics steps per frame (the model's timestep is set
    to 1 / (fps * substeps) on a copy). The first frame starts exactly on the reference with its
    velocity. `model` needs nq == nv (slide and hinge joints only), e.g. simbench.generation.bodies.load_model.
    """
    qpos_ref = np.asarray(qpos_ref, dtype=float)
    if model.nq != model.nv:
        raise ValueError("simulate needs nq == nv (slide and hinge joints only)")
    if qpos_ref.ndim != 2 or qpos_ref.shape[1] != model.nq:
        raise ValueError(f"qpos_ref must be (T, {model.nq}), got {qpos_ref.shape}")
    if not (fps > 0 and substeps >= 1 and kp >= 0 and kd >= 0):
        raise ValueError("need fps > 0, substeps >= 1, kp >= 0, kd >= 0")
    m = copy.copy(model)
    m.opt.timestep = 1.0 / (fps * substeps)
    d = mujoco.MjData(m)
    vel, acc = reference_derivatives(qpos_ref, fps)
    T, n = qpos_ref.shape
    out = np.empty_like(qpos_ref)
    d.qpos[:], d.qvel[:] = qpos_ref[0], vel[0]
    mujoco.mj_forward(m, d)
    out[0] = d.qpos
    force = np.zeros(n)
    for t in range(1, T):
        for k in range(substeps):
            a = k / substeps  # the current state's time, as a fraction of the frame interval
            q_ref = (1 - a) * qpos_ref[t - 1] + a * qpos_ref[t]
            qd_ref = (1 - a) * vel[t - 1] + a * vel[t]
            qdd_ref = (1 - a) * acc[t - 1] + a * acc[t]
            mujoco.mj_step1(m, d)
            desired = qdd_ref + kp * (q_ref - d.qpos) + kd * (qd_ref - d.qvel)
            mujoco.mj_mulM(m, d, force, desired)
            d.qfrc_applied[:] = force + d.qfrc_bias - d.qfrc_passive
            mujoco.mj_step2(m, d)
        out[t] = d.qpos
    return out
