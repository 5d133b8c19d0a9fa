"""CAMP, the paper's planner, one file per stage: ``guides`` (arm guides), ``layering``, ``hand_rrt`` (the layered
Hand-RRT), ``arm_relaxation`` (midpoint checks and local arm relaxation), ``shortcut`` (hand shortcuts), ``ranking``
and ``pipeline`` (Algorithm 1, one short call per stage). The VMP encoding (``camp_warp.vmp``) and the optimiser
(``camp_warp.optimize``) sit beside the package, which they do not depend on."""
