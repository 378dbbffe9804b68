"""Path planning for heterogeneous fleets: DSFC-HCBS, plain CBS, ECBS, prioritized, lifelong.

Entry points (pure functions, see api.py): `plan(grid, agents, targets, constraints, budget,
release=...)` and `plan_leg(...)` for one robot's next leg; `legs.LegPlanner` is the one leg
planner with reservations (lifelong mode and the swarm's planner service,
gcbha.swarm.service, both drive it); `validate.validate` checks any plan;
`planfile.read_plan` / `write_plan` do `gcbha.plan/1`.

Modules, one job each: world (flat grid tables), paths (a path and its occupancy), constraints,
astar (low level), mdd, conflicts, rectangle and corridor (symmetry reasoning), cbs (high
level), prioritized, reservation_book (what each robot of a fleet holds, and when), legs
(legs searched against it and booked there), lifelong (the event loop over legs), validate,
plan (result data), planfile, api, cli, distance.
"""
