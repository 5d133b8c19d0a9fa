"""The one OMPL RRT-Connect (camp_warp/rrt_connect.py)."""

import gc
import weakref

import numpy as np

from camp_warp.rrt_connect import RRTConnectSetup


def test_a_dropped_rrt_connect_search_is_freed():
    # OMPL keeps the validity and edge callbacks; were they to reach the setup, OMPL's objects would hold
    # themselves through them, out of the garbage collector's reach: every search would stay in memory, and each
    # worker process would report them as leaked when it exits.
    from ompl import base as ob

    def valid(x):
        return not (0.4 < x[0] < 0.6 and x[1] < 0.8)    # a wall with a gap above it

    def motion(a, b):
        return all(valid(a + s * (b - a)) for s in np.linspace(0.0, 1.0, 50))

    search = RRTConnectSetup(np.zeros(2), np.ones(2), 3, valid, motion, 0.2, np.array([0.1, 0.1]),
                             np.array([0.9, 0.1]))
    search.ss.solve(ob.timedPlannerTerminationCondition(2.0))
    assert search.ss.haveExactSolutionPath()
    path = search.states()
    assert all(valid(x) for x in path) and all(motion(a, b) for a, b in zip(path[:-1], path[1:]))
    alive = weakref.ref(search)
    del search
    gc.collect()
    assert alive() is None
