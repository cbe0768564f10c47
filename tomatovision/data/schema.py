"""The on-disk dataset format: constants shared by the writer and the loader (docs/format.md)."""
FORMAT_VERSION = 1
ANNOTATIONS = "annotations.json"
RGB_DIR = "rgb"
DEPTH_DIR = "depth"
CATEGORIES = [
    {"id": 1, "name": "fruit", "supercategory": "tomato"},
    {"id": 2, "name": "peduncle", "supercategory": "tomato"},
    {"id": 3, "name": "main_stem", "supercategory": "tomato"},
    {"id": 4, "name": "calyx", "supercategory": "tomato"},
    {"id": 5, "name": "leaf", "supercategory": "plant"},
]
CATEGORY_ID = {c["name"]: c["id"] for c in CATEGORIES}
INTRINSICS_FIELDS = ("fx", "fy", "cx", "cy", "width", "height", "depth_scale")
