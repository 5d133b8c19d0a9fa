"""Collision checks on the capsule model, for every search and the ranking: ``Checker`` (one interface, a CPU probe
backend for OMPL's one-at-a-time checks and a batch backend for the hand search and the ranking's violations), and
the hand search's nearest-node queries.
"""

from __future__ import annotations


import numpy as np
import warp as wp

from camp_warp.collision import (DistanceProbe, forward_kinematics_device, forward_kinematics_recorded,
                                self_distance_device, world_distance_device)
from camp_warp.device import LAUNCHES, Replay, launch
from camp_warp.io import ObstacleArrays, put_robot
from camp_warp.kernels import search as ks
from camp_warp.types import Robot
from camp_warp.validation import lever_bounds


def arm_capsule_mask(robot) -> np.ndarray:
    """(ncapsule,) bool: capsules that no hand joint moves (arm links, palm)."""
    return ~robot.body_dofs[robot.capsule_body][:, robot.n_arm:].any(axis=1)


NODE_MARGIN = 0.002   # [m] the hand search's nodes keep this clearance, for robustness against the exact check
BACKENDS = ("probe", "batch")


class _FreeTest:
    """The fused free test (``kernels/search.free_kernel``) of one checker and input width: one launch per call
    however many configurations, its arrays kept between calls (grown when a batch needs more rows) and its launch
    recorded once and replayed over the first B rows."""

    def __init__(self, checker: "Checker", width: int):
        self.checker, self.width = checker, width
        r, dev = checker.robot, checker.ra.device
        self._lower = wp.array(r.lower, dtype=wp.float64, device=dev)
        self._upper = wp.array(r.upper, dtype=wp.float64, device=dev)
        held = np.zeros(1) if checker.hand is None else checker.hand   # a 1-entry array where nothing is held
        self._held = wp.array(np.asarray(held, np.float64), dtype=wp.float64, device=dev)
        self._checked = wp.array(checker.caps.astype(np.int32), dtype=int, device=dev)
        chosen = r.self_pairs[checker.pairs] if len(checker.pairs) else np.zeros((1, 2), np.int32)
        self._pairs = wp.array(np.ascontiguousarray(chosen, np.int32), dtype=wp.vec2i, device=dev)
        # Only the bodies that carry a checked capsule or pair, and their ancestors (earlier in MuJoCo's order).
        used = np.concatenate([np.asarray(checker.caps, int).ravel(), r.self_pairs[checker.pairs].ravel()])
        self._nbody = int(r.capsule_body[used].max()) + 1 if len(used) else 1
        self._any = wp.zeros(1, dtype=int, device=dev)
        self._cmds = {}
        self._allocate(64)

    def _allocate(self, capacity: int) -> None:
        dev = self.checker.ra.device
        self.capacity, self._rows, self._cmds = capacity, None, {}
        self._q = wp.zeros((capacity, self.width), dtype=wp.float64, device=dev)
        self._item = wp.zeros(capacity, dtype=int, device=dev)
        self._ok = wp.zeros(capacity, dtype=int, device=dev)
        self._scratch = self._scratch_rows(capacity)
        self._host = dev == "cpu"
        if self._host:   # on the CPU, .numpy() views the arrays' own memory: writes reach the kernel, no copies
            self._q_np, self._item_np, self._ok_np, self._any_np = (
                self._q.numpy(), self._item.numpy(), self._ok.numpy(), self._any.numpy())

    def _scratch_rows(self, rows: int, make=wp.zeros) -> list[wp.array]:
        """The kernel's per-configuration scratch (every row written before it is read): (rows, n), (rows, nbody)
        and (rows, ncapsule) arrays."""
        c, dev = self.checker, self.checker.ra.device
        n, nbody, ncap = c.robot.n, c.ra.nbody, c.robot.ncapsule
        return [make((rows, n), dtype=float, device=dev), make((rows, nbody), dtype=wp.vec3, device=dev),
                make((rows, nbody), dtype=wp.quat, device=dev), make((rows, n), dtype=wp.vec3, device=dev),
                make((rows, n), dtype=wp.vec3, device=dev), make((rows, ncap), dtype=wp.vec3, device=dev),
                make((rows, ncap), dtype=wp.vec3, device=dev)]

    def _launch(self, rows: int, q: wp.array, item: wp.array, stop_at_first: int, scratch, ok: wp.array,
                record: bool = False):
        """``ks.free_kernel`` over ``rows`` configurations (recorded, not run, with ``record``)."""
        c = self.checker
        ra, obs = c.ra, c.obs
        return launch(ks.free_kernel, dim=rows,
                      inputs=[ra.body_parent, ra.body_pos, ra.body_quat, ra.body_jntadr, ra.body_jntnum, ra.jnt_type,
                              ra.jnt_qidx, ra.jnt_pos, ra.jnt_axis, ra.jnt_qpos0, ra.capsule_body, ra.capsule_p0,
                              ra.capsule_p1, ra.capsule_radius, self._lower, self._upper, self._checked, self._pairs,
                              len(c.pairs), self._nbody, c.margin, item, obs.start, obs.type, obs.pos, obs.quat, obs.size,
                              obs.plane_start, obs.planes, obs.radius, q, self._held, stop_at_first, *scratch],
                      outputs=[ok, self._any], device=ra.device, record=record)

    def _cmd(self, stop_at_first: int):
        if stop_at_first not in self._cmds:
            cmd = Replay(self._launch(self.capacity, self._q, self._item, stop_at_first, self._scratch, self._ok,
                                      record=True))
            if self._rows is not None:    # over the rows the other recording runs over, not the whole capacity
                cmd.set_dim((self._rows,))
            self._cmds[stop_at_first] = cmd
        return self._cmds[stop_at_first]

    def on_device(self, q: wp.array, item: wp.array) -> wp.array:
        """Verdicts (B,) int of configurations q (B, width) already on the device, in one plain launch."""
        nb = q.shape[0]
        ok = wp.empty(nb, dtype=int, device=self.checker.ra.device)
        self._launch(nb, q, item, 0, self._scratch_rows(nb, wp.empty), ok)
        self.checker.launches += 1
        return ok

    def __call__(self, q: np.ndarray, scene_index, stop_at_first: bool) -> np.ndarray | bool:
        """(B,) bool verdicts of configurations q (B, width); with ``stop_at_first``, whether all are free."""
        nb = len(q)
        if nb > self.capacity:
            self._allocate(max(nb, 2 * self.capacity))
        if self._host:
            self._q_np[:nb] = q
            self._item_np[:nb] = 0 if scene_index is None else scene_index
            self._any_np[0] = 0
        else:
            dev = self.checker.ra.device
            wp.copy(self._q, wp.array(np.ascontiguousarray(q, np.float64), dtype=wp.float64, device=dev),
                    count=nb * self.width)
            item = np.zeros(nb, np.int32) if scene_index is None else np.ascontiguousarray(scene_index, np.int32)
            wp.copy(self._item, wp.array(item, dtype=int, device=dev), count=nb)
            self._any.zero_()
        cmd = self._cmd(int(stop_at_first))
        if nb != self._rows:
            for other in self._cmds.values():
                other.set_dim((nb,))
            self._rows = nb
        cmd()
        LAUNCHES.add()
        self.checker.launches += 1
        if stop_at_first:
            return bool((self._any_np if self._host else self._any.numpy())[0] == 0)
        return (self._ok_np[:nb] if self._host else self._ok.numpy()[:nb]) != 0


PUSHES_KEPT = 2   # recorded pushes a checker keeps: a hand search sweep's two (interior and end layers)
REPEL_ROWS_MIN = 1024   # the smallest row capacity of ``Checker.repel``'s kept buffers


class _Push:
    """``Checker.repel_device`` of one batch of rows (its configurations, scene indices and movable joints), with
    its own arrays and its launches recorded once: ``iterations`` x (kinematics (2), obstacle and self distances,
    the rows below their margins, the move, its application), each iteration replaying the same launches. A push
    ``kept`` for later calls replays them on CUDA as one graph, on the CPU through ``Replay``: the same kernels on
    the same inputs as launching them one by one, so the same result."""

    def __init__(self, checker: "Checker", qd: wp.array, item: wp.array, joints: np.ndarray, iterations: int,
                 margin: float, max_step: float, kept: bool = False):
        r, ra, dev = checker.robot, checker.ra, checker.ra.device
        nb = qd.shape[0]
        mask = np.zeros(r.n, np.int32)
        mask[joints] = 1
        self_margin = 0.002
        self.inputs = (qd, item)                       # kept alive: the recorded launches hold their addresses
        self.movable = wp.array(mask, dtype=int, device=dev)
        self.move = wp.empty((nb, r.n), dtype=float, device=dev)
        self.rows = wp.empty((nb, r.ncapsule + r.npair), dtype=int, device=dev)
        self.nrows = wp.empty(nb, dtype=int, device=dev)
        # The penalty reads only the distances below its margins, and their gradients: the rest are not computed.
        kin, cmds = forward_kinematics_recorded(ra, qd, r.ncapsule)
        d, _, g, world = world_distance_device(ra, checker.obs, item, kin, r.ncapsule, True, record=True,
                                               grad_below=margin, exact_below=margin, exact_creases=False)
        ds, gs, own = self_distance_device(ra, kin, r.npair, True, record=True, grad_below=self_margin)
        rows = launch(ks.penetrating_rows_kernel, dim=nb, inputs=[d, margin, ds, r.npair, self_margin],
                      outputs=[self.rows, self.nrows], device=dev, record=True)
        move = launch(ks.penalty_move_kernel, dim=(nb, r.n),
                      inputs=[d, g, margin, ds, gs, self_margin, self.rows, self.nrows, self.movable],
                      outputs=[self.move], device=dev, record=True)
        apply = launch(ks.apply_move_kernel, dim=nb, inputs=[qd, self.move, max_step, checker._lower,
                                                             checker._upper], device=dev, record=True)
        self.arrays = (kin, d, g, ds, gs)
        self.cmds = [c for c in (*cmds, world, own, rows, move, apply) if c is not None]
        self.iterations = iterations
        self.launches = iterations * len(self.cmds)
        self.graph = None
        self.replays = [c.launch for c in self.cmds]
        if kept and wp.get_device(dev).is_cuda:
            with wp.ScopedCapture(device=dev, force_module_load=False) as capture:
                for _ in range(iterations):
                    for c in self.cmds:
                        c.launch()
            self.graph = capture.graph
        elif kept:
            self.replays = [Replay(c) for c in self.cmds]

    def __call__(self) -> None:
        if self.graph is not None:
            wp.capture_launch(self.graph)
        else:
            for _ in range(self.iterations):
                for replay in self.replays:
                    replay()
        LAUNCHES.add(self.launches)


class Checker:
    """Collision checks on the capsule model, for every search: configurations of one or many scenes (``free``,
    ``distances``, ``clearance``), straight motions (``motion_free``) and the push out of collision (``repel``).

    A configuration is free when it is within the joint limits, every checked capsule keeps more than ``margin``
    from the obstacles of its scene and no checked self pair touches. One interface, two backends:

    - ``"probe"``: on Warp's CPU device, with the arrays kept and the launches replayed (``collision.DistanceProbe``),
      for the many small checks of OMPL's searches (one state or one edge at a time); reductions on the host.
    - ``"batch"``: launches per call on the obstacles' device, ``free``'s verdict reduced there (``kernels/search``)
      so that only (B,) values come back, for the hand search's batches of thousands.

    Both read the same kernels: their verdicts agree (``tests/test_checkers.py``).

    Args:
        robot: the robot; ``obs`` the obstacles of its scenes (``io.put_obstacles``), on the checker's device;
            ``scene_index`` of each call says whose obstacles a configuration meets (default: the first scene's).
        margin: [m] the clearance from obstacles a free configuration keeps (more than).
        capsules: (ncapsule,) bool, the capsules checked (default: all): against the obstacles, and the self pairs
            between two of them.
        hand: a hand configuration (n_hand,) held fixed: every input is then an arm configuration (B, n_arm), and
            only the arm's joint limits are checked (the arm guides').
        step: [m] for ``motion_free``: the largest motion of any robot point between the checked configurations
            (joint steps bounded by each joint's lever arm, as the exact check densifies).
        exact_below: obstacle distances above it are only known to be above it (cheaper; ``free`` reads no more):
            ``None`` for ``margin``; ``distances`` and ``clearance`` are always exact.
        backend: ``"probe"`` or ``"batch"`` (see above); the probe runs on the CPU only.
    """

    def __init__(self, robot: Robot, obs: ObstacleArrays, margin: float = 0.0, capsules: np.ndarray | None = None,
                 hand: np.ndarray | None = None, step: float | None = None, exact_below: float | None = None,
                 backend: str = "batch"):
        if backend not in BACKENDS:
            raise ValueError(f"backend must be one of {BACKENDS}, got {backend!r}")
        if backend == "probe" and obs.device != "cpu":
            raise ValueError(f"the probe backend runs on Warp's cpu device, not {obs.device!r}")
        self.robot, self.obs, self.backend = robot, obs, backend
        self.ra = put_robot(robot, obs.device)
        self.margin = float(margin)
        self.mask = np.ones(robot.ncapsule, bool) if capsules is None else np.asarray(capsules, bool)
        self.caps = np.flatnonzero(self.mask)
        pairs = robot.self_pairs
        self.pairs = np.flatnonzero(self.mask[pairs[:, 0]] & self.mask[pairs[:, 1]]) if len(pairs) else \
            np.zeros(0, int)
        self.hand = None if hand is None else np.asarray(hand, float)
        self.step = None if step is None else float(step)
        self.lever = lever_bounds(robot) if step is not None else None
        self.exact_below = self.margin if exact_below is None else float(exact_below)
        self.launches = 0
        self.calls = 0
        self._probes: dict[float, DistanceProbe] = {}
        self._free_tests: dict[int, _FreeTest] = {}
        self._pushes: dict[tuple, _Push] = {}
        self._repel_rows: dict[int, tuple[wp.array, wp.array]] = {}
        if backend == "batch":
            dev = obs.device
            self._lower = wp.array(robot.lower.astype(np.float32), dtype=float, device=dev)
            self._upper = wp.array(robot.upper.astype(np.float32), dtype=float, device=dev)

    @classmethod
    def exact(cls, scenes, margin: float, step: float, device: str) -> "Checker":
        """Whole-robot configurations of ``scenes`` against exact obstacle distances (the baselines'): the probe on
        the CPU, the batch backend elsewhere."""
        from camp_warp.io import put_obstacles

        return cls(scenes[0].robot, put_obstacles([s.obstacles for s in scenes], device), margin, step=step,
                   exact_below=np.inf, backend="probe" if device == "cpu" else "batch")

    # -- configurations
    def _full(self, q: np.ndarray) -> np.ndarray:
        """Whole-robot configurations (B, n) of inputs, the held hand appended."""
        if self.hand is None:
            return q
        out = np.empty((len(q), self.robot.n), np.float32)
        out[:, : self.robot.n_arm] = q
        out[:, self.robot.n_arm:] = self.hand
        return out

    def _within(self, q: np.ndarray) -> np.ndarray:
        k = q.shape[1]
        return np.all((q >= self.robot.lower[:k]) & (q <= self.robot.upper[:k]), axis=1)

    def _probe(self, exact_below: float) -> DistanceProbe:
        """A probe of the checked capsules (obstacle distances of the first ones up to the last checked, and their
        pairs), kept per ``exact_below``."""
        if exact_below not in self._probes:
            last = int(self.caps[-1]) + 1 if len(self.caps) else 0
            partial = len(self.caps) < self.robot.ncapsule
            self._probes[exact_below] = DistanceProbe(
                self.robot, self.ra, self.obs, capsules=last if partial else None,
                pairs=self.pairs if partial else None, exact_below=exact_below)
        return self._probes[exact_below]

    def _put(self, q: np.ndarray, scene_index) -> tuple[wp.array, wp.array]:
        dev = self.ra.device
        qd = wp.array(np.ascontiguousarray(q, np.float32), dtype=float, device=dev)
        if scene_index is None:
            item = wp.zeros(len(q), dtype=int, device=dev)
        else:
            item = wp.array(np.ascontiguousarray(scene_index, np.int32), dtype=int, device=dev)
        return qd, item

    def _measure(self, q: np.ndarray, scene_index, exact_below: float, own: bool = True
                 ) -> tuple[np.ndarray, np.ndarray | None]:
        """Obstacle distances (B, measured capsules) and self distances (B, checked pairs; with ``own``) of
        whole-robot configurations q."""
        if self.backend == "probe":
            return self._probe(exact_below)(q, scene_index)
        r = self.robot
        qd, item = self._put(q, scene_index)
        kin = forward_kinematics_device(self.ra, qd, r.ncapsule)
        d, _, _ = world_distance_device(self.ra, self.obs, item, kin, r.ncapsule, False, exact_below=exact_below)
        self.launches += 3
        if not own:
            return d.numpy(), None
        ds, _ = self_distance_device(self.ra, kin, r.npair, False)
        self.launches += 1
        return d.numpy(), ds.numpy()[:, self.pairs]

    def _free_test(self, width: int) -> _FreeTest:
        if width not in self._free_tests:
            self._free_tests[width] = _FreeTest(self, width)
        return self._free_tests[width]

    def free(self, q: np.ndarray, scene_index: np.ndarray | None = None) -> np.ndarray:
        """(B,) bool for configurations q (B, n) (arm configurations (B, n_arm) with a held hand): one launch of
        the fused test, which stops each configuration's check at its first failure."""
        q = np.atleast_2d(q)
        if not len(q):
            return np.zeros(0, bool)
        self.calls += 1
        return self._free_test(q.shape[1])(q, scene_index, False)

    def all_free(self, q: np.ndarray, scene_index: np.ndarray | None = None) -> bool:
        """Whether every configuration of q is free (``free(q).all()``), checked in order and, on the CPU, ended
        at the first that is not: a motion's check in one launch."""
        q = np.atleast_2d(q)
        if not len(q):
            return True
        self.calls += 1
        return self._free_test(q.shape[1])(q, scene_index, True)

    def _smallest(self, q: np.ndarray, scene_index, caps: np.ndarray, own: bool
                  ) -> tuple[np.ndarray, np.ndarray | None]:
        """Exact smallest obstacle distance (B,) over the capsules ``caps`` (indices, at least one) and, with
        ``own``, the smallest distance (B,) over the checked self pairs (inf without pairs) of whole-robot
        configurations q; on the device, each reduced there to one number per configuration."""
        if self.backend == "probe":
            d, ds = self._measure(q, scene_index, np.inf, own)
            return d[:, caps].min(axis=1), (None if not own else ds.min(axis=1) if ds.shape[1] else
                                            np.full(len(q), np.inf))
        r, dev = self.robot, self.ra.device
        qd, item = self._put(q, scene_index)
        kin = forward_kinematics_device(self.ra, qd, r.ncapsule)
        d, _, _ = world_distance_device(self.ra, self.obs, item, kin, r.ncapsule, False)
        env = _row_min(d, caps)
        self.launches += 4
        if not own:
            return env, None
        if not len(self.pairs):
            return env, np.full(len(q), np.inf, np.float32)
        ds, _ = self_distance_device(self.ra, kin, r.npair, False)
        self.launches += 2
        return env, _row_min(ds, self.pairs)

    def distances(self, q: np.ndarray, scene_index: np.ndarray | None = None) -> tuple[np.ndarray, np.ndarray]:
        """Exact smallest obstacle distance (B,) of the checked capsules and smallest self-pair distance (B,) (inf
        without pairs) of configurations q."""
        q = np.atleast_2d(q)
        self.calls += 1
        return self._smallest(self._full(q), scene_index, self.caps, True)

    def clearance(self, q: np.ndarray, scene_index: np.ndarray | None = None,
                  capsules: np.ndarray | None = None) -> np.ndarray:
        """(B,) exact smallest obstacle distance of the ``capsules`` (a bool mask; default: the checked ones)."""
        q = np.atleast_2d(q)
        return self._smallest(self._full(q), scene_index,
                              self.caps if capsules is None else np.flatnonzero(capsules), False)[0]

    def motion_free(self, a: np.ndarray, b: np.ndarray, scene: int = 0) -> bool:
        """Whether the straight motion from a (free) to b is free, densified by ``step``: every eighth point first,
        then the rest, in one launch that ends at the first point in collision."""
        n = max(1, int(np.ceil(np.abs(b - a) @ self.lever[: len(a)] / self.step)))
        s = np.arange(1, n + 1) / n
        pts = a + s[:, None] * (b - a)
        coarse = np.zeros(n, bool)
        coarse[n - 1:: -8] = True
        return self.all_free(np.concatenate([pts[coarse], pts[~coarse]]), np.full(n, scene))

    def violation(self, q: np.ndarray, scene_of: np.ndarray) -> np.ndarray:
        """Largest constraint violation (C,) of candidates q (C, T, n) of scenes ``scene_of`` (C,): the deepest
        penetration of any waypoint [m] plus the largest joint-limit excess [rad] (the ranking after the coarse
        stage); every waypoint of every candidate in one batch."""
        c, t, n = q.shape
        env, own = self.distances(q.reshape(-1, n), np.repeat(scene_of, t))
        worst = np.maximum(-env.reshape(c, t).min(axis=1), 0.0)
        if self.robot.npair:
            worst = np.maximum(worst, np.maximum(-own.reshape(c, t).min(axis=1), 0.0))
        r = self.robot
        return worst + np.maximum(q - r.upper, 0).max(axis=(1, 2)) + np.maximum(r.lower - q, 0).max(axis=(1, 2))

    # -- the hand search's push out of collision
    def repel(self, q: np.ndarray, scene_index: np.ndarray, joints: np.ndarray, iterations: int = 4,
              margin: float = 0.008, max_step: float = 0.08) -> np.ndarray:
        """Moves the given joints of configurations q (B, n) out of collision by a few gradient steps on the
        soft penalty sum (margin - d)^2 over capsule distances (environment, and self pairs under 2 mm): a cheap
        projection of samples onto the feasible fiber. Each step moves no joint by more than ``max_step`` and
        stays within the limits. The iterations run on the device, one launch per kernel each, for the whole
        batch; the configurations come back once, in float32 precision (within the exact limits)."""
        if len(q) == 0:
            return q
        nb, dev = len(q), self.ra.device
        if not wp.get_device(dev).is_cuda:      # one thread on the CPU: no rows beyond the batch
            qd, item = self._put(q, scene_index)
            self.repel_device(qd, item, joints, iterations, margin, max_step)
            return np.clip(qd.numpy().astype(float), self.robot.lower, self.robot.upper)
        # On CUDA the rows go into kept buffers of a power-of-two capacity, pushed whole by a kept push (rows are
        # pushed independently: the ones past B, left from earlier calls, change nothing), so that calls of
        # similar size replay one graph.
        cap = max(REPEL_ROWS_MIN, 1 << (nb - 1).bit_length())
        if cap not in self._repel_rows:
            self._repel_rows = {cap: (wp.zeros((cap, self.robot.n), dtype=float, device=dev),
                                      wp.zeros(cap, dtype=int, device=dev))}      # one capacity kept at a time
        qd, item = self._repel_rows[cap]
        qd[:nb].assign(np.ascontiguousarray(q, np.float32))
        item[:nb].assign(np.zeros(nb, np.int32) if scene_index is None else np.ascontiguousarray(scene_index, np.int32))
        self.repel_device(qd, item, joints, iterations, margin, max_step, reuse=True)
        # Held at a limit, a joint sits at its float32 copy, which can lie a few 1e-9 rad outside (where ``free``,
        # which compares with the exact limits, would reject the sample).
        return np.clip(qd[:nb].numpy().astype(float), self.robot.lower, self.robot.upper)

    def repel_device(self, qd: wp.array, item: wp.array, joints: np.ndarray, iterations: int = 4,
                     margin: float = 0.008, max_step: float = 0.08, reuse: bool = False) -> None:
        """``repel`` of float32 configurations (B, n) on the checker's device, in place (``item``: (B,) scene
        indices): no host transfer. ``reuse``: the same rows (the same arrays) are pushed again later, as the hand
        search's layers do: the push is recorded once (``_Push``) and replayed."""
        key = (qd.ptr, item.ptr, qd.shape[0], tuple(int(j) for j in joints), iterations, margin, max_step)
        push = self._pushes.pop(key, None) if reuse else None
        if push is None:
            while reuse and len(self._pushes) >= PUSHES_KEPT:      # the least recently used goes first
                self._pushes.pop(next(iter(self._pushes)))
            push = _Push(self, qd, item, joints, iterations, margin, max_step, kept=reuse)
        if reuse:
            self._pushes[key] = push                  # the most recent last
        push()
        self.launches += push.launches

    def free_device(self, q: wp.array, item: wp.array) -> wp.array:
        """``free`` of whole-robot float64 configurations (B, n) already on the checker's device (``item``: (B,)
        scene indices): (B,) int verdicts, left there."""
        test = self._free_test(q.shape[1])
        return test.on_device(q, item)


def _row_min(values: wp.array, cols: np.ndarray) -> np.ndarray:
    """(B,) smallest of ``values[:, cols]`` (a (B, m) float32 device array), reduced on its device."""
    dev = values.device
    if not len(cols):                     # nothing measured: nothing is near
        return np.full(values.shape[0], np.inf, np.float32)
    out = wp.empty(values.shape[0], dtype=float, device=dev)
    launch(ks.row_min_kernel, dim=values.shape[0],
           inputs=[values, wp.array(np.asarray(cols, np.int32), dtype=int, device=dev)], outputs=[out], device=dev)
    return out.numpy()


# The hand search's nearest-node queries, on the checker's device (pure geometry of hand configurations).
def nearest(device: str, targets: np.ndarray, nodes: np.ndarray, counts: np.ndarray) -> np.ndarray:
    """Per block k: for each row of ``targets[k]`` (S, h), the index of the nearest of the first ``counts[k]`` (>= 1)
    rows of ``nodes[k]`` (N, h) in the max norm, the first on ties: (K, S), all blocks in one launch."""
    k, s, h = targets.shape
    n = nodes.shape[1]
    best = wp.empty(k * s, dtype=int, device=device)
    launch(ks.nearest_node_kernel, dim=k * s,
           inputs=[wp.array(np.ascontiguousarray(targets.reshape(k * s, h)), dtype=wp.float64, device=device),
                   wp.array(np.repeat(np.arange(k, dtype=np.int32), s), dtype=int, device=device),
                   wp.array(np.ascontiguousarray(nodes.reshape(k * n, h)), dtype=wp.float64, device=device),
                   wp.array((np.arange(k) * n).astype(np.int32), dtype=int, device=device),
                   wp.array(np.asarray(counts, np.int32), dtype=int, device=device)],
           outputs=[best], device=device)
    return best.numpy().astype(int).reshape(k, s)


def closest_pairs(device: str, a, b, a_start: np.ndarray, a_count: np.ndarray,
                  b_start: np.ndarray, b_count: np.ndarray, col0: int = 0) -> tuple[np.ndarray, np.ndarray]:
    """Per block pair p (rows a_start[p]:+a_count[p] of ``a`` against b_start[p]:+b_count[p] of ``b``, each at least
    one row), the ``ks.CLOSEST_KEPT`` closest row pairs in the max norm over the columns from ``col0`` on, nearest
    first, equal distances by flat index: (P, K) flat indices i * b_count[p] + j (-1 where fewer) and (P, K)
    float64 distances (inf where fewer); all pairs in one launch. ``a`` and ``b``: float64 arrays, NumPy or already
    on the device."""
    n = len(a_start)
    flat = wp.empty((n, ks.CLOSEST_KEPT), dtype=int, device=device)
    gap = wp.empty((n, ks.CLOSEST_KEPT), dtype=wp.float64, device=device)
    rows = [x if isinstance(x, wp.array) else wp.array(np.ascontiguousarray(x), dtype=wp.float64, device=device)
            for x in (a, b)]
    launch(ks.closest_pairs_kernel, dim=n,
           inputs=[*rows, *(wp.array(np.asarray(x, np.int32), dtype=int, device=device)
                            for x in (a_start, a_count, b_start, b_count)), int(col0)],
           outputs=[flat, gap], device=device)
    return flat.numpy().astype(int), gap.numpy()
