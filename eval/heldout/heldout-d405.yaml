# Held out (issue 25, stop 27): never tune on it; report on it. Build: tomatovision dataset build eval/heldout/heldout-d405.yaml;
# the tomato-synth-v1 generator, another seed.
name: heldout-d405
description: held-out D405 frames, seed 27001
generator:
  camera: d405
  z_range: [0.15, 0.8]
  noise_scale: 1.0
seed: 27001
frames: 60
splits: {test: 1.0}
