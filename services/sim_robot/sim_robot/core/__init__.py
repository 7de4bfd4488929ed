"""The simulator's pure code: world, rendering, camera, map, planner, Nav2 action core, clock."""
