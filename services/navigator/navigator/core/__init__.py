"""The navigator's pure core (no bus, no I/O): goals (what is sent), results (how a goal
ended), status (the robot's word), runs (the goals followed)."""
