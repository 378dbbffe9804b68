"""gcbha: group consensus-driven auction for heterogeneous warehouse robot fleets.

This folder holds only the entry scripts and what every command shares (`flags`: the type
and range of every flag, and the parser); the packages live in agents/, planner/,
scenarios/, transport/ and experiments/.
"""
