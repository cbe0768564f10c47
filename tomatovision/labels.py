"""Per-fruit 3D ground truth, computed from the scene geometry (never from an estimator)."""
from __future__ import annotations

from dataclasses import asdict, dataclass, field

APPROACH_LABELS = ("left", "front", "right", "blocked")
CATEGORIES = ("I", "II", "III")


@dataclass
class FruitLabel:
    """3D label of one fruit in its image's camera frame (metres, degrees; docs/conventions.md)."""

    fruit_id: int
    center: tuple[float, float, float]
    semi_axes: tuple[float, float, float]  # (along growth axis, two transverse)
    growth_axis: tuple[float, float, float]
    phi_deg: float
    theta_deg: float
    approach: str
    category: str
    visible_fraction: float
    distance_m: float
    radius_m: float = 0.0  # volume-equivalent sphere radius
    fruit_type: str = "round"
    ripeness: str = "red"
    clearance_m: dict = field(default_factory=dict)  # free length per direction: front/left/right
    peduncle_angle_deg: float = 0.0  # angle between peduncle direction at the fruit and toward-camera

    def __post_init__(self) -> None:
        if self.approach not in APPROACH_LABELS:
            raise ValueError(f"approach must be one of {APPROACH_LABELS}, got {self.approach!r}")
        if self.category not in CATEGORIES:
            raise ValueError(f"category must be one of {CATEGORIES}, got {self.category!r}")

    def to_dict(self) -> dict:
        return asdict(self)

    @classmethod
    def from_dict(cls, d: dict) -> "FruitLabel":
        d = dict(d)
        for k in ("center", "semi_axes", "growth_axis"):
            d[k] = tuple(float(x) for x in d[k])
        known = set(cls.__dataclass_fields__)
        return cls(**{k: v for k, v in d.items() if k in known})
