"""``tomatovision review``: a local web page to review a labelled RGB-D dataset and label fruits by hand.

``tomatovision.review.app.create_app`` (needs fastapi and uvicorn: ``pip install 'tomatovision[review]'``),
``tomatovision.review.store.LabelStore`` (the human labels in annotations.json; no web dependency).
See docs/review.md.
"""
