"""The step kernels over whole fleets: classic (the spec's model) and sim (the realistic model), each step loop a list of stages from bitshox_ti.physics; runtime (Taichi's start-up)."""
