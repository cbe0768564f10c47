# Sim-to-real (issue 13): the generator's "photo" style (tomatovision/synth/photo.py, docs/realism.md) on a
# 1024 x 768 photo camera. Trusses of 10-20 fruits, serrated leaves, clutter, hard light with cast shadows,
# out-of-focus photographic backgrounds, a phone's tone curve, depth of field, sharpening, noise and JPEG.
# Models trained on its train split are meant for real photos; the default benchmark stays tomato-synth-v1.
name: tomato-synth-photo
description: >
  Phone-camera-like views (1024x768, about 63 deg HFOV) of tomato trusses at 0.2-1.1 m, fruits about
  15-250 px: the photo style of the generator (sim-to-real), depth rendered with the D435 stereo model.
generator:
  camera: phone
  z_range: [0.2, 1.1]
  noise_scale: 1.0
  style: photo
seed: 20261216
frames: 600
splits: {train: 0.7, val: 0.15, test: 0.15}
fingerprint: tomato-synth-photo.fingerprint.json.gz
