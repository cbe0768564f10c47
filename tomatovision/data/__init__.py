"""Dataset format, loaders and writers."""
from .errors import DatasetError, Skip
from .loader import Dataset, load
from .sample import Sample
from .writer import DatasetWriter

__all__ = ["Dataset", "DatasetError", "DatasetWriter", "Sample", "Skip", "load"]
