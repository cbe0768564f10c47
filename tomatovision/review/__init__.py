"""``tomatovision review``: a local web page to review an RGB-D dataset, label fruits by hand and turn
predictions (a COCO results file or a zoo model) into fruit labels.

``tomatovision.review.app.create_app`` (needs fastapi and uvicorn: ``pip install 'tomatovision[review]'``),
``tomatovision.review.store.LabelStore`` (the labels in annotations.json; no web dependency),
``tomatovision.review.candidates`` (predictions as label candidates, the annotation an accepted one becomes).
See docs/review.md.
"""
