"""The rule baseline: gap acceptance on predicted conflicts, from the observation alone.

It sees what a decision node sees (the observation matrix and the task) plus static
map knowledge: the ego's route for the task (``mtd_ros.sim.env.ego_route``). Each step:

1. locate the ego on its route and predict every other vehicle at constant velocity
   over a short horizon (centre and both ends of the car, so that a car standing
   across the route blocks it over its length); a predicted point within
   ``corridor`` metres of the route is a point where that vehicle will be *on* the
   ego's path, at a known time. Vehicles behind the ego in its own lane are left
   out (they follow it); a car driving ahead along the route is the lead car, and a
   car standing across the route ahead is an obstacle to stop behind.
2. a speed profile of the ego conflicts with that prediction when the ego is within
   ``reach`` metres (along the route) of such a point less than ``pet`` seconds
   before or after the other vehicle is there: a post-encroachment-time gap check.
3. before the line, while the ego can still stop there at 1 m/s^2: accept the gap
   (speed up) when "speed up from now on" is conflict-free and the ego is within
   ``commit_time`` of the line (further out the prediction is not worth committing
   to) or would still be able to stop after speeding up. Otherwise approach as fast
   as keeps it able to stop before the line (at most ``approach_speed`` while a
   conflict is predicted), so that it is near the line, still rolling, when a gap
   comes. Once it cannot stop before the line it is committed: it takes the fastest
   conflict-free profile (speed up; cruise, then speed up; slow down, then speed
   up), or speeds up to clear the junction when none is.
4. a lead car caps the action at the fastest one that keeps a stopping gap.

``predict=map`` (the ``rule_map`` policy, with the parameters chosen for it) replaces the
straight line of step 1 by the map: each car is placed on the lane that fits its
observed position and heading (``mtd_ros.policies.paths``) and predicted along every
path it can still take (all three turns before the junction, its own lane inside it),
at its speed and, if it is slower than ``accel_below``, also speeding up at ``accel``.
Where a predicted car drives along the route it is a car to follow, not a crossing.

``merge_pet`` (off by default) keeps, instead, every predicted point along the route as a conflict too, and asks a
wider gap of the paths that end on the ego's exit lane: a car that merges in ahead or behind is in the same lane
afterwards, so 0.4 s between the two at the merge is a collision a second later. ``lead_angle`` widens the heading
difference under which a car on the route ahead is the lead car (one turning onto the ego's lane ahead of it).
``waiting_gap`` (off by default) predicts a standing car within that distance of the standing ego as standing
only: it waits for the ego, and predicting it moving off would have the two wait for each other until the episode
times out.

``assess`` returns the quantities a decision is made of (``ASSESSMENT``), for a learner to
see (``mtd_ros.gpt.inputs``). A check at the commitment, tried and not shipped, lives in
``mtd_ros.research.commit_check`` (the ``rule_map_commit`` policy).

The ego's kinematics (its speed limit, the frame time of the env's integration and
the decision period) come from the ``ScenarioConfig`` the policy is built with
(``make_policy("rule", scenario=config)``; the evaluator and the decision node pass
the one they run), so ``--scenario max_speed=...`` changes the rule's predictions too.

A step's loops over the cars, their paths and the ego's profiles are compiled (``kernels``, Numba: ~0.2 ms a
step where NumPy array code took ~0.8 ms); what does not change between steps (the lanes' paths as flat arrays,
which part of each path comes near the route, a grid of the route's samples, the profiles' times) is made once per
process. The one-car-at-a-time code they replaced is kept as the tests' reference (``tests/rule_reference.py``,
``tests/test_rule_arrays.py``).

The package, one job a module: ``ego`` (the ego model: its speed profiles and whether it can still stop),
``predict`` (the predictor: the other cars' conflict points and the lead car), ``decide`` (the decision:
``RulePolicy`` and ``MapRulePolicy``), ``assess`` (``ASSESSMENT``, the decision's quantities for a learner) and
``kernels`` (the compiled loops of the other three).
"""

from mtd_ros.policies.rule.assess import ASSESSMENT
from mtd_ros.policies.rule.decide import MAP_DEFAULTS, MapRulePolicy, RulePolicy
from mtd_ros.policies.rule.ego import ACC, EGO_LENGTH, braking_distance, ego_profile
from mtd_ros.policies.rule.predict import sq_dist

__all__ = ["ACC", "ASSESSMENT", "EGO_LENGTH", "MAP_DEFAULTS", "MapRulePolicy", "RulePolicy", "braking_distance",
           "ego_profile", "sq_dist"]
