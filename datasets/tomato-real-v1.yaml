# Real greenhouse photos (issue 21): the "Tomato Detection" set (MakeML; Kaggle andrewmvd/tomato-detection),
# 895 close-range photos, 4 930 fruit boxes, CC0 1.0. Box-only (no masks, peduncles or depth).
# The split is the source's, with near-duplicate photos kept on one side (tomato-real-v1.split.json, made by
# 'tomatovision dataset split-real tomato-real-v1 --write'); the test split's photos are in the repository
# (tomato-real-v1-test/, CC0), so a fresh clone scores every fruit model on them without the source folder.
name: tomato-real-v1
description: >
  895 real greenhouse photos (400x500 / 500x400, red and green fruit, many partly hidden by leaves), 4 930
  fruit boxes (Pascal VOC), de-duplicated split.
source:
  format: voc
  folder: ../shared/data/tomato-detection-voc
  url: https://www.kaggle.com/datasets/andrewmvd/tomato-detection
  licence: CC0-1.0
split_file: tomato-real-v1.split.json
test_copy: tomato-real-v1-test
