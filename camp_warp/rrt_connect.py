"""The one OMPL RRT-Connect: set-up over a box the caller gives, solve under an iteration count, a time limit or a
stop rule, and the path's states after one of two simplifications. The arm guides and the baselines' searches both
go through it (each with its own box, rule and simplification, as the paper's settings and each method's measured
defaults ask); OMPL types stay in this module."""

from __future__ import annotations

import numpy as np


def _state_reader(n: int):
    """``state -> (n,) array`` for OMPL states of n dimensions."""
    def to_np(state) -> np.ndarray:
        return np.array([state[i] for i in range(n)])
    return to_np


class RRTConnectSetup:
    """OMPL RRT-Connect over the box [lo, hi], seeded, between two states.

    ``valid(x)`` says whether a state (n,) is free and ``motion(a, b)`` whether the straight edge between two is;
    ``resolution`` is OMPL's state-checking resolution (a fraction of the space's extent), unused while ``motion``
    checks every edge. ``ss`` is the set-up ``og.SimpleSetup``, ``si`` its space information, ``to_np`` turns an
    OMPL state into an array. The motion validator lives as long as this object."""

    def __init__(self, lo: np.ndarray, hi: np.ndarray, seed: int, valid, motion, step_range: float,
                 start: np.ndarray, goal: np.ndarray, resolution: float = 0.01):
        from ompl import base as ob
        from ompl import geometric as og
        from ompl import util as ou

        n = self.n = len(lo)
        ou.setLogLevel(ou.LOG_NONE)   # reseeding in a reused worker logs an error, yet runs repeat exactly
        ou.RNG.setSeed(int(seed) % (2**31 - 1) + 1)
        space = ob.RealVectorStateSpace(n)
        bounds = ob.RealVectorBounds(n)
        for i in range(n):
            bounds.setLow(i, float(lo[i]))
            bounds.setHigh(i, float(hi[i]))
        space.setBounds(bounds)
        self.ss = og.SimpleSetup(space)
        self.si = self.ss.getSpaceInformation()
        # The callbacks OMPL keeps must not reach this object: OMPL's objects would then hold themselves through
        # them, beyond the reach of Python's garbage collector, and every search would stay in memory.
        to_np = self.to_np = _state_reader(n)

        class EdgeValidator(ob.MotionValidator):
            def checkMotion(self, s1, s2, *args):
                return bool(motion(to_np(s1), to_np(s2)))

        self.ss.setStateValidityChecker(lambda s: bool(valid(to_np(s))))
        self._validator = EdgeValidator(self.si)
        self.si.setMotionValidator(self._validator)
        self.si.setStateValidityCheckingResolution(resolution)
        planner = og.RRTConnect(self.si)
        planner.setRange(step_range)
        self.ss.setPlanner(planner)
        a, b = space.allocState(), space.allocState()
        for i in range(n):
            a[i] = float(start[i])
            b[i] = float(goal[i])
        self.ss.setStartAndGoalStates(a, b)
        self.ss.setup()

    def solve(self, iterations: int | None = None, seconds: float | None = None, stop=None) -> bool:
        """Searches until ``iterations`` termination checks have passed, or ``seconds`` of wall time, or ``stop()``
        says so (checked with the iteration count); True when it found an exact solution. ``self.iterations``: the
        termination checks the search made (one per planner iteration, and OMPL's own)."""
        import time

        from ompl import base as ob

        calls = [0]
        until = None if seconds is None else time.perf_counter() + float(seconds)

        def done() -> bool:
            calls[0] += 1
            if iterations is not None and calls[0] > iterations:
                return True
            if until is not None and time.perf_counter() > until:
                return True
            return stop is not None and bool(stop())

        self.ss.solve(ob.PlannerTerminationCondition(done))
        self.iterations = calls[0]
        return bool(self.ss.haveExactSolutionPath())

    def simplified(self, how: str, seconds: float | None = None) -> np.ndarray:
        """(M, n) states of the solution path after ``how``: "ompl" (``SimpleSetup.simplifySolution``, for at most
        ``seconds`` when given: none at all where that is not positive), "reduce" (vertex reduction, close vertices
        collapsed, vertex reduction again) or "none"."""
        from ompl import geometric as og

        if how == "ompl":
            if seconds is None:
                self.ss.simplifySolution()
            elif seconds > 0:            # (OMPL reads a duration of 0 as no limit)
                self.ss.simplifySolution(float(seconds))
            return self.states()
        path = self.ss.getSolutionPath()
        if how == "reduce":
            simplifier = og.PathSimplifier(self.si)
            simplifier.reduceVertices(path)
            simplifier.collapseCloseVertices(path)
            simplifier.reduceVertices(path)
        elif how != "none":
            raise ValueError(f"unknown simplification {how!r}")
        return self.states(path)

    def states(self, path=None) -> np.ndarray:
        """(M, n) states of ``path`` (an ``og.PathGeometric``; default: the solution path)."""
        path = self.ss.getSolutionPath() if path is None else path
        return np.array([self.to_np(s) for s in path.getStates()])
