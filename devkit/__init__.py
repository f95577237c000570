"""What the tests, the demo, the samples and the benchmarks build their scenes and riders from:
synthetic riders and vehicle motions for the solver (synthetic.py, no bpy) and the braking demo
shot with its helpers (demo_scene.py). Not part of the extension."""
