# Held out (issue 25, stop 27): never tune on it; report on it. Build: tomatovision dataset build eval/heldout/heldout-d435.yaml;
# the tomato-synth-d435 generator, another seed.
name: heldout-d435
description: held-out D435 frames, seed 27002
generator:
  camera: d435
  z_range: [0.25, 1.0]
  noise_scale: 1.0
labels:
  ee_radius_m: 0.040
  sweep_length_m: 0.25
seed: 27002
frames: 60
splits: {test: 1.0}
