# A second benchmark for generalisation (issue 12): another seed, the RealSense D435, and a z-range that
# reaches inside the D435's minimum depth range (0.28 m), so estimators must refuse fruit without depth.
# Tune on train / val only; the test split is for reporting (docs/evaluation.md "What was tuned").
name: tomato-synth-d435
description: >
  Eye-in-hand RealSense D435 views (640x480, 1 mm depth steps, 50 mm baseline) of tomato trusses at
  0.25-1.0 m: the generator of tomato-synth-v1 with another seed, camera and distance range.
generator:
  camera: d435
  z_range: [0.25, 1.0]
  noise_scale: 1.0
labels:
  ee_radius_m: 0.040
  sweep_length_m: 0.25
seed: 20261215
frames: 300
splits: {train: 0.5, val: 0.2, test: 0.3}
fingerprint: tomato-synth-d435.fingerprint.json.gz
