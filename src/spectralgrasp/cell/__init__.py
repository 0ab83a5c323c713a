"""The sorting cell: robot interface, the simulated MuJoCo cell, and the sorting loop."""
