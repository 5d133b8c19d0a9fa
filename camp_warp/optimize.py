"""Batched trajectory optimisation over the VMP weights of every candidate of every scene (Adam).

Adam was chosen by measurement (``benchmarks/optimizer_choice.py``, numbers in ``benchmarks/NOTES.md``): on CAMP's
coarse-stage problems it matches L-BFGS with a line search at equal gradient counts and needs no host read, so an
iteration can be one CUDA graph; steepest descent falls behind.

One iteration is a fixed sequence of launches (decode, FK, witness distances, the penalised slots, waypoint
gradient, weight gradient, Adam, step counter) with no host read, so on CUDA it is captured once as a graph and
replayed.

Objective per candidate (weights per candidate, so coarse and fine candidates can share a launch):
    J = lambda_qual J_qual + lambda_col J_col + lambda_limit J_limit + sum_r anchor_r ||w_r - w_r0||^2
J_qual: squared adjacent differences plus squared five-point accelerations of the decoded waypoints;
J_col: sum over waypoints of (margin - d)^2 for every capsule-obstacle pair and self pair whose distance d is below
the margin (every obstacle, not only the nearest, so the cost stays smooth where two obstacles are equally near);
J_limit: squared violations of the joint limits and of the per-step velocity bound (v_max * dt). The decoded
waypoints are clamped to the joint limits (gradients pass straight through), so joint limits hold exactly.
"""

from __future__ import annotations

import time
from dataclasses import dataclass

import numpy as np
import warp as wp

from camp_warp.device import LAUNCHES, launch

from camp_warp.collision import forward_kinematics_device
from camp_warp.io import ObstacleArrays, RobotArrays
from camp_warp.kernels import fk as kfk
from camp_warp.kernels import trajectory as kt
from camp_warp.types import Robot
from camp_warp.vmp import Basis


@dataclass
class StageWeights:
    """Objective weights of one stage, per candidate."""

    quality: float
    collision: float
    limit: float
    arm_anchor: float
    hand_anchor: float


class TrajectoryOptimizer:
    """Holds the device state of C candidates and runs iterations on it."""

    def __init__(self, robot: Robot, ra: RobotArrays, obstacles: ObstacleArrays, basis: Basis,
                 cand_scene: np.ndarray, q_first: np.ndarray, q_last: np.ndarray, w0: np.ndarray,
                 weights: list[StageWeights], margin: float, duration: float, learning_rate: float):
        dev = ra.device
        self.device = dev
        self.robot, self.ra, self.obs, self.basis = robot, ra, obstacles, basis
        self.margin = float(margin)
        self.lr = float(learning_rate)
        c, k, n = w0.shape
        t = len(basis.phase)
        self.shape = (c, t, n)

        def arr(x, dtype=float):
            return wp.array(np.ascontiguousarray(x, dtype=np.float32 if dtype is float else None), dtype=dtype,
                            device=dev)

        self.lower = arr(robot.lower)
        self.upper = arr(robot.upper)
        self.basis_d = arr(basis.matrices)
        self.joint_basis = wp.array(basis.joint_basis.astype(np.int32), dtype=int, device=dev)
        self.n_basis = wp.array(basis.n_basis.astype(np.int32), dtype=int, device=dev)
        self.phase = arr(basis.phase)
        self.q_first = arr(q_first)
        self.q_last = arr(q_last)
        self.w0 = arr(w0)
        self.w = arr(w0)
        self.m = wp.zeros_like(self.w)
        self.v = wp.zeros_like(self.w)
        self.wgrad = wp.zeros_like(self.w)
        self.q = wp.zeros(self.shape, dtype=float, device=dev)
        self.q_raw = wp.zeros(self.shape, dtype=float, device=dev)
        self.qgrad = wp.zeros(self.shape, dtype=float, device=dev)
        self.step = wp.zeros(1, dtype=int, device=dev)
        self.item_scene = wp.array(np.repeat(cand_scene.astype(np.int32), t), dtype=int, device=dev)
        nslot = robot.ncapsule + robot.npair
        self.penalty = wp.zeros((c * t, nslot), dtype=float, device=dev)
        self.wrench = [wp.zeros((c * t, nslot), dtype=wp.vec3, device=dev) for _ in range(4)]
        self.active = wp.zeros((c * t, nslot), dtype=int, device=dev)
        self.nactive = wp.zeros(c * t, dtype=int, device=dev)
        self.cand_weights = arr([[s.quality, s.collision, s.limit] for s in weights])
        self.anchor = arr([[s.arm_anchor, s.hand_anchor] for s in weights])
        self.vmax_step = arr(robot.velocity_limit * duration / (t - 1))
        self._graph = None
        self.launches = 0

    # -- one iteration -------------------------------------------------------------------------------------------
    def _decode(self):
        c, t, n = self.shape
        launch(kt.decode_kernel, dim=(c, t, n),
                  inputs=[self.basis_d, self.joint_basis, self.phase, self.lower, self.upper, self.q_first,
                          self.q_last, self.w], outputs=[self.q, self.q_raw], device=self.device)

    def _penalty(self):
        """FK of the decoded waypoints, then the collision penalty and its wrenches; returns the kinematics."""
        c, t, n = self.shape
        ra, obs = self.ra, self.obs
        kin = forward_kinematics_device(ra, self.q.reshape((c * t, n)), self.robot.ncapsule)
        launch(kt.wrench_kernel, dim=(c * t, self.penalty.shape[1]),
               inputs=[ra.capsule_radius, ra.pairs, self.item_scene, obs.start, obs.type, obs.pos, obs.quat,
                       obs.size, obs.plane_start, obs.planes, self.margin, kin.p0, kin.p1],
               outputs=[self.penalty, *self.wrench], device=self.device)
        return kin

    def _active_slots(self):
        launch(kt.active_slots_kernel, dim=self.penalty.shape[0], inputs=[self.penalty],
               outputs=[self.active, self.nactive], device=self.device)

    def _iteration(self):
        c, t, n = self.shape
        ra = self.ra
        self._decode()
        kin = self._kin = self._penalty()
        self._active_slots()
        launch(kt.waypoint_grad_kernel, dim=(c, t, n),
                  inputs=[ra.capsule_body, ra.pairs, ra.body_dofs, ra.q_type, self.lower, self.upper,
                          self.vmax_step, self.cand_weights, self.q, self.q_raw, self.active, self.nactive,
                          *self.wrench, kin.janchor, kin.jaxis],
                  outputs=[self.qgrad], device=self.device)
        launch(kt.weight_grad_kernel, dim=self.w.shape,
                  inputs=[self.basis_d, self.joint_basis, self.n_basis, self.anchor, self.w, self.w0, self.qgrad],
                  outputs=[self.wgrad], device=self.device)
        launch(kt.increment_kernel, dim=1, inputs=[self.step], device=self.device)
        launch(kt.adam_kernel, dim=self.w.shape,
                  inputs=[self.lr, 0.9, 0.999, self.step, self.wgrad, self.m, self.v, self.w], device=self.device)

    # decode, FK bodies, FK capsules, wrench, active slots, waypoint grad, weight grad, step, Adam
    LAUNCHES_PER_ITERATION = 9

    # Iterations between two readings of the clock on CUDA, where a deadline is given (each reading waits for the
    # device). On the CPU, where a launch returns when its kernel has run, the clock is read after every iteration:
    # 25 iterations of a batch of four scenes there take about 3 s.
    CLOCK_EVERY = 25

    def run(self, iterations: int, deadline: float | None = None) -> int:
        """``iterations`` optimiser steps: a captured graph on CUDA, plain launches on the CPU. With ``deadline`` (a
        ``time.perf_counter()`` value) the clock is read every CLOCK_EVERY iterations on CUDA (after the device has
        caught up) and after every iteration on the CPU, and no further iterations start once it has passed.
        Returns the iterations run."""
        if iterations <= 0:
            return 0
        if deadline is not None:
            done = 0
            every = self.CLOCK_EVERY if wp.get_device(self.device).is_cuda else 1
            while done < iterations and time.perf_counter() <= deadline:
                chunk = min(every, iterations - done)
                self.run(chunk)
                wp.synchronize_device(self.device)
                done += chunk
            return done
        if wp.get_device(self.device).is_cuda:
            if self._graph is None:
                before = dict(LAUNCHES.counts)
                # Load the iteration's own modules before capturing. Forcing every module to load at capture
                # would also compile each Warp module imported so far but never launched on this device
                # (MuJoCo-Warp's, once a validation has imported it): 90 s inside the first coarse stage on an
                # H200 that followed a validation.
                wp.load_module(kt, device=self.device)
                wp.load_module(kfk, device=self.device)
                with wp.ScopedCapture(device=self.device, force_module_load=False) as cap:
                    self._iteration()
                self._graph = cap.graph
                LAUNCHES.counts = before   # capturing records the launches, it does not run them
            for _ in range(iterations):
                wp.capture_launch(self._graph)
                LAUNCHES.add(self.LAUNCHES_PER_ITERATION)
        else:
            for _ in range(iterations):
                self._iteration()
        self.launches += iterations * self.LAUNCHES_PER_ITERATION
        return iterations

    def gradient(self) -> np.ndarray:
        """dJ/dw at the current weights (C, K, n), without stepping (for tests)."""
        self._iteration_no_step()
        return self.wgrad.numpy().astype(float)

    def _iteration_no_step(self):
        lr = self.lr
        self.lr = 0.0
        # Copies: on the CPU, numpy() is a view of the array that the iteration is about to overwrite.
        w, m, v, s = (a.numpy().copy() for a in (self.w, self.m, self.v, self.step))
        self._iteration()
        self.w.assign(w)
        self.m.assign(m)
        self.v.assign(v)
        self.step.assign(s)
        self.lr = lr

    def objective(self) -> np.ndarray:
        """J of every candidate at the current weights (C,), float64 on the host from one decode, FK and penalty
        launch: for line searches and measurements, not for the graph-captured iterations."""
        c, t, n = self.shape
        self._decode()
        self._penalty()
        q = self.q.numpy().astype(float)
        q_raw = self.q_raw.numpy().astype(float)
        cw_ = self.cand_weights.numpy().astype(float)
        dq = np.diff(q, axis=1)
        acc = (-q[:, :-4] + 16 * q[:, 1:-3] - 30 * q[:, 2:-2] + 16 * q[:, 3:-1] - q[:, 4:]) / 12.0
        quality = (dq ** 2).sum(axis=(1, 2)) + (acc ** 2).sum(axis=(1, 2))
        collision = self.penalty.numpy().astype(float).reshape(c, -1).sum(axis=1)
        lo, hi = self.robot.lower, self.robot.upper
        vstep = self.vmax_step.numpy().astype(float)
        limit = (np.maximum(q_raw - hi, 0) ** 2 + np.maximum(lo - q_raw, 0) ** 2).sum(axis=(1, 2)) \
            + (np.maximum(np.abs(dq) - vstep, 0) ** 2).sum(axis=(1, 2))
        w, w0 = self.w.numpy().astype(float), self.w0.numpy().astype(float)
        anchor = self.anchor.numpy().astype(float)
        rows = np.arange(w.shape[1])[None, :, None] < self.n_basis.numpy()[self.joint_basis.numpy()][None, None, :]
        dev = ((w - w0) ** 2 * rows)
        groups = self.joint_basis.numpy()
        deviation = sum(anchor[:, r] * dev[:, :, groups == r].sum(axis=(1, 2)) for r in (0, 1))
        return cw_[:, 0] * quality + cw_[:, 1] * collision + cw_[:, 2] * limit + deviation

    def decoded(self) -> np.ndarray:
        self._decode()
        return self.q.numpy().astype(float)

    def weights(self) -> np.ndarray:
        return self.w.numpy().astype(float)
