"""A loaded image: its RGB-D frame, instances and per-fruit 3D labels."""
from __future__ import annotations

from dataclasses import dataclass, field

from ..frame import RGBDFrame
from ..instances import Instances
from ..labels import FruitLabel


@dataclass
class Sample:
    image_id: int
    frame: RGBDFrame
    instances: Instances
    fruits: list[FruitLabel] = field(default_factory=list)
    split: str | None = None
    file_name: str = ""

    def __repr__(self) -> str:
        return (f"Sample(image_id={self.image_id}, split={self.split!r}, file_name={self.file_name!r}, "
                f"{self.instances!r}, {len(self.fruits)} fruit labels)")

    def fruit(self, fruit_id: int) -> FruitLabel:
        for f in self.fruits:
            if f.fruit_id == fruit_id:
                return f
        raise KeyError(f"image {self.image_id} has no fruit_id {fruit_id}")
