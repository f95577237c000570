"""Rigs as arrays and names: what a skeleton's bones are (the humanoid mapper), with no bpy, so
plain Python (the solver's tests, a farm's scripts) can use it."""
