"""tomatovision: offline perception evaluation for tomato-harvesting robots."""
from .camera import CameraIntrinsics
from .frame import RGBDFrame
from .instances import Instance, Instances
from .labels import FruitLabel

__version__ = "0.1.0"
__all__ = ["CameraIntrinsics", "FruitLabel", "Instance", "Instances", "RGBDFrame", "__version__"]
