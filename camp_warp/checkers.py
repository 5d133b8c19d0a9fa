"""Collision checks of configurations and motions on the capsule model, for every search.

- ``ArmChecker``: the arm and palm of one scene with the hand held (the arm guides' OMPL checks), on the CPU.
- ``BatchChecker``: configurations of many scenes in one launch, reduced on the device (the hand search).
- ``CapsuleChecker``: full configurations and motions densified by robot-point motion (the baselines).
- ``violation``: the largest constraint violation per candidate (the ranking after the coarse stage).
"""

from __future__ import annotations

from typing import Sequence

import numpy as np
import warp as wp

from camp_warp.collision import DistanceProbe, forward_kinematics_device, self_distance_device, world_distance_device
from camp_warp.device import launch
from camp_warp.io import ObstacleArrays, RobotArrays, put_obstacles, put_robot
from camp_warp.kernels import search as ks
from camp_warp.types import Robot, Scene
from camp_warp.validation import lever_bounds


def arm_capsule_mask(robot) -> np.ndarray:
    """(ncapsule,) bool: capsules that no hand joint moves (arm links, palm)."""
    return ~robot.body_dofs[robot.capsule_body][:, robot.n_arm:].any(axis=1)


class ArmChecker:
    """Batched validity of arm configurations for one scene (hand at a fixed posture, fingers ignored), on the CPU,
    where the guide searches run."""

    def __init__(self, scene: Scene, hand: np.ndarray, margin: float = 0.0):
        from camp_warp.collision import DistanceProbe
        from camp_warp.io import put_obstacles, put_robot

        self.scene = scene
        self.robot = scene.robot
        self.hand = np.asarray(hand, float)
        self.margin = margin
        mask = arm_capsule_mask(self.robot)
        self.caps = np.flatnonzero(mask)
        pairs = self.robot.self_pairs
        # Only the arm and palm are measured: obstacle distances up to the last of their capsules, and their pairs.
        # The checks read only whether a distance clears the margin; ``clearance`` has its own exact probe.
        self._probe_args = (self.robot, put_robot(self.robot, "cpu"), put_obstacles([scene.obstacles], "cpu"))
        self._probe_kw = dict(capsules=int(self.caps[-1]) + 1 if len(self.caps) else 0,
                              pairs=np.flatnonzero(mask[pairs[:, 0]] & mask[pairs[:, 1]]))
        self.probe = DistanceProbe(*self._probe_args, **self._probe_kw, exact_below=margin)
        self._exact: DistanceProbe | None = None
        self.calls = 0

    def _distances(self, arm: np.ndarray, probe: DistanceProbe | None = None) -> tuple[np.ndarray, np.ndarray]:
        q = np.empty((len(arm), self.robot.n), np.float32)
        q[:, : self.robot.n_arm] = arm
        q[:, self.robot.n_arm:] = self.hand
        return (probe or self.probe)(q)

    def clearance(self, arm: np.ndarray) -> np.ndarray:
        """(B,) smallest distance of the arm and palm capsules to the obstacles."""
        from camp_warp.collision import DistanceProbe

        if self._exact is None:
            self._exact = DistanceProbe(*self._probe_args, **self._probe_kw)
        return self._distances(arm, self._exact)[0][:, self.caps].min(axis=1)

    def valid(self, arm: np.ndarray) -> np.ndarray:
        """(B,) bool for arm configurations (B, n_arm)."""
        arm = np.atleast_2d(arm)
        within = np.all((arm >= self.robot.lower[: self.robot.n_arm]) & (arm <= self.robot.upper[: self.robot.n_arm]),
                        axis=1)
        d, ds = self._distances(arm)
        self.calls += 1
        env_ok = d[:, self.caps].min(axis=1) > self.margin
        own_ok = ds.min(axis=1) > 0.0 if ds.shape[1] else np.ones(len(arm), bool)
        return within & env_ok & own_ok


NODE_MARGIN = 0.002   # [m] nodes keep this clearance from obstacles, for robustness against the exact check


class BatchChecker:
    """Collision-free test for configurations of many scenes in one launch (capsule model).

    Every call reads back only per-configuration values ((B,) verdicts, (B, n) configurations): the per-capsule
    and per-pair distances and gradients are reduced on the device (``kernels/search.py``).
    """

    def __init__(self, robot: Robot, ra: RobotArrays, obs: ObstacleArrays, margin: float = NODE_MARGIN):
        self.robot, self.ra, self.obs, self.margin = robot, ra, obs, margin
        self.launches = 0
        dev = ra.device
        self._lower = wp.array(robot.lower.astype(np.float32), dtype=float, device=dev)
        self._upper = wp.array(robot.upper.astype(np.float32), dtype=float, device=dev)

    def _put(self, q: np.ndarray, scene_index: np.ndarray) -> tuple[wp.array, wp.array]:
        dev = self.ra.device
        qd = wp.array(np.ascontiguousarray(q, np.float32), dtype=float, device=dev)
        item = wp.array(np.ascontiguousarray(scene_index, np.int32), dtype=int, device=dev)
        return qd, item

    def free(self, q: np.ndarray, scene_index: np.ndarray) -> np.ndarray:
        """(B,) bool for configurations q (B, n) of scenes ``scene_index`` (B,)."""
        if len(q) == 0:
            return np.zeros(0, bool)
        r, dev = self.robot, self.ra.device
        qd, item = self._put(q, scene_index)
        kin = forward_kinematics_device(self.ra, qd, r.ncapsule)
        d, _, _ = world_distance_device(self.ra, self.obs, item, kin, r.ncapsule, False, exact_below=self.margin)
        ds, _ = self_distance_device(self.ra, kin, r.npair, False)
        ok = wp.empty(len(q), dtype=int, device=dev)
        launch(ks.clear_kernel, dim=len(q), inputs=[d, self.margin, ds, r.npair], outputs=[ok], device=dev)
        self.launches += 5
        within = np.all((q >= r.lower) & (q <= r.upper), axis=1)
        return within & (ok.numpy() != 0)

    def nearest(self, targets: list[np.ndarray], nodes: list[np.ndarray]) -> list[np.ndarray]:
        """Per block k: for each row of ``targets[k]`` (S_k, h), the index of the nearest row of ``nodes[k]``
        (N_k >= 1, h) in the max norm, the first on ties; all blocks in one launch."""
        dev = self.ra.device
        sizes, counts = [len(t) for t in targets], [len(n) for n in nodes]
        owner = np.repeat(np.arange(len(targets), dtype=np.int32), sizes)
        best = wp.empty(int(sum(sizes)), dtype=int, device=dev)
        launch(ks.nearest_node_kernel, dim=len(best),
               inputs=[wp.array(np.concatenate(targets), dtype=wp.float64, device=dev),
                       wp.array(owner, dtype=int, device=dev),
                       wp.array(np.concatenate(nodes), dtype=wp.float64, device=dev),
                       wp.array(np.r_[0, np.cumsum(counts)[:-1]].astype(np.int32), dtype=int, device=dev),
                       wp.array(np.asarray(counts, np.int32), dtype=int, device=dev)],
               outputs=[best], device=dev)
        self.launches += 1
        return np.split(best.numpy().astype(int), np.cumsum(sizes)[:-1])

    def closest_pairs(self, a: np.ndarray, b: np.ndarray, a_start: np.ndarray, a_count: np.ndarray,
                      b_start: np.ndarray, b_count: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Per block pair p (rows a_start[p]:+a_count[p] of ``a`` against b_start[p]:+b_count[p] of ``b``, each at
        least one row), the ``ks.CLOSEST_KEPT`` closest row pairs in the max norm, nearest first, equal distances
        by flat index: (P, K) flat indices i * b_count[p] + j (-1 where fewer) and (P, K) float64 distances (inf
        where fewer); all pairs in one launch."""
        dev = self.ra.device
        n = len(a_start)
        flat = wp.empty((n, ks.CLOSEST_KEPT), dtype=int, device=dev)
        gap = wp.empty((n, ks.CLOSEST_KEPT), dtype=wp.float64, device=dev)
        launch(ks.closest_pairs_kernel, dim=n,
               inputs=[wp.array(np.ascontiguousarray(a), dtype=wp.float64, device=dev),
                       wp.array(np.ascontiguousarray(b), dtype=wp.float64, device=dev),
                       *(wp.array(np.asarray(x, np.int32), dtype=int, device=dev)
                         for x in (a_start, a_count, b_start, b_count))],
               outputs=[flat, gap], device=dev)
        self.launches += 1
        return flat.numpy().astype(int), gap.numpy()

    def clearance(self, q: np.ndarray, scene_index: np.ndarray, capsules: np.ndarray) -> np.ndarray:
        """(B,) smallest environment distance of the selected capsules (a bool mask) for configurations q."""
        qd, item = self._put(q, scene_index)
        kin = forward_kinematics_device(self.ra, qd, self.robot.ncapsule)
        d, _, _ = world_distance_device(self.ra, self.obs, item, kin, self.robot.ncapsule, False)
        self.launches += 3
        return d.numpy()[:, capsules].min(axis=1)

    def repel(self, q: np.ndarray, scene_index: np.ndarray, joints: np.ndarray, iterations: int = 4,
              margin: float = 0.008, max_step: float = 0.08) -> np.ndarray:
        """Moves the given joints of configurations q (B, n) out of collision by a few gradient steps on the
        soft penalty sum (margin - d)^2 over capsule distances (environment, and self pairs under 2 mm): a cheap
        projection of samples onto the feasible fiber. Each step moves no joint by more than ``max_step`` and
        stays within the limits. The iterations run on the device, one launch per kernel each, for the whole
        batch; the configurations come back once, in float32 precision (within the exact limits)."""
        if len(q) == 0:
            return q
        r, dev = self.robot, self.ra.device
        qd, item = self._put(q, scene_index)
        mask = np.zeros(r.n, np.int32)
        mask[joints] = 1
        movable = wp.array(mask, dtype=int, device=dev)
        move = wp.empty((len(q), r.n), dtype=float, device=dev)
        rows = wp.empty((len(q), r.ncapsule + r.npair), dtype=int, device=dev)
        nrows = wp.empty(len(q), dtype=int, device=dev)
        self_margin = 0.002
        for _ in range(iterations):
            # The penalty reads only the distances below its margins, and their gradients: the rest are not computed.
            kin = forward_kinematics_device(self.ra, qd, r.ncapsule)
            d, _, g = world_distance_device(self.ra, self.obs, item, kin, r.ncapsule, True, grad_below=margin,
                                            exact_below=margin, exact_creases=False)   # a push out
            ds, gs = self_distance_device(self.ra, kin, r.npair, True, grad_below=self_margin)
            launch(ks.penetrating_rows_kernel, dim=len(q), inputs=[d, margin, ds, r.npair, self_margin],
                   outputs=[rows, nrows], device=dev)
            launch(ks.penalty_move_kernel, dim=(len(q), r.n),
                   inputs=[d, g, margin, ds, gs, self_margin, rows, nrows, movable], outputs=[move], device=dev)
            launch(ks.apply_move_kernel, dim=len(q), inputs=[qd, move, max_step, self._lower, self._upper],
                   device=dev)
            self.launches += 7
        # Held at a limit, a joint sits at its float32 copy, which can lie a few 1e-9 rad outside (where ``free``,
        # which compares with the exact limits, would reject the sample).
        return np.clip(qd.numpy().astype(float), r.lower, r.upper)


class CapsuleChecker:
    """Collision-free test of full configurations of several scenes on the capsule model, one launch per kernel.

    A configuration is free when it is within the joint limits, every capsule keeps ``margin`` from the obstacles
    of its scene and every self pair is apart. Motions are densified so that no robot point moves more than
    ``step`` between checked configurations (joint steps bounded by each joint's lever arm, as the exact check).
    """

    def __init__(self, scenes: Sequence[Scene], margin: float, step: float, device: str = "cpu"):
        self.robot = scenes[0].robot
        self.ra = put_robot(self.robot, device)
        self.obs = put_obstacles([s.obstacles for s in scenes], device)
        self.margin, self.step, self.device = float(margin), float(step), device
        self.lever = lever_bounds(self.robot)
        self.calls = 0
        # The searches' one-state and one-motion checks run on the CPU; there a probe keeps the arrays.
        self._probe = DistanceProbe(self.robot, self.ra, self.obs) if device == "cpu" else None

    def distances(self, q: np.ndarray, scene_index: np.ndarray | None = None):
        """Smallest obstacle distance (B,) and smallest self-pair distance (B,) of configurations q (B, n)."""
        r = self.robot
        self.calls += 1
        if self._probe is not None:
            d, ds = self._probe(q, scene_index)
        else:
            qd = wp.array(np.ascontiguousarray(q, np.float32), dtype=float, device=self.device)
            if scene_index is None:
                item = wp.zeros(len(q), dtype=int, device=self.device)
            else:
                item = wp.array(np.ascontiguousarray(scene_index, np.int32), dtype=int, device=self.device)
            kin = forward_kinematics_device(self.ra, qd, r.ncapsule)
            d, _, _ = world_distance_device(self.ra, self.obs, item, kin, r.ncapsule, False)
            ds, _ = self_distance_device(self.ra, kin, r.npair, False)
            d, ds = d.numpy(), ds.numpy()
        own = ds.min(axis=1) if r.npair else np.full(len(q), np.inf)
        return d.min(axis=1), own

    def free(self, q: np.ndarray, scene_index: np.ndarray | None = None) -> np.ndarray:
        q = np.atleast_2d(q)
        if not len(q):
            return np.zeros(0, bool)
        r = self.robot
        within = np.all((q >= r.lower) & (q <= r.upper), axis=1)
        env, own = self.distances(q, scene_index)
        return within & (env > self.margin) & (own > 0.0)

    def motion_free(self, a: np.ndarray, b: np.ndarray, scene: int = 0) -> bool:
        """Whether the straight motion from a (free) to b is free: every eighth point first, then the rest."""
        n = max(1, int(np.ceil(np.abs(b - a) @ self.lever / self.step)))
        s = np.arange(1, n + 1) / n
        pts = a + s[:, None] * (b - a)
        coarse = np.zeros(n, bool)
        coarse[n - 1:: -8] = True
        index = np.full(n, scene)
        if not self.free(pts[coarse], index[coarse]).all():
            return False
        return bool(self.free(pts[~coarse], index[~coarse]).all())


def violation(robot, ra, obs, scene_of, q) -> np.ndarray:
    """Largest constraint violation per candidate on the capsule model (penetration [m] plus joint-limit excess
    [rad]); one launch per kernel for all candidates of all scenes."""
    import warp as wp

    from camp_warp.collision import forward_kinematics_device, self_distance_device, world_distance_device

    c, t, n = q.shape
    dev = ra.device
    qd = wp.array(np.ascontiguousarray(q.reshape(-1, n), np.float32), dtype=float, device=dev)
    item = wp.array(np.repeat(scene_of.astype(np.int32), t), dtype=int, device=dev)
    kin = forward_kinematics_device(ra, qd, robot.ncapsule)
    d, _, _ = world_distance_device(ra, obs, item, kin, robot.ncapsule, False)
    ds, _ = self_distance_device(ra, kin, robot.npair, False)
    worst = np.maximum(-d.numpy().reshape(c, -1).min(axis=1), 0.0)
    if robot.npair:
        worst = np.maximum(worst, np.maximum(-ds.numpy().reshape(c, -1).min(axis=1), 0.0))
    lim = np.maximum(q - robot.upper, 0).max(axis=(1, 2)) + np.maximum(robot.lower - q, 0).max(axis=(1, 2))
    return worst + lim
