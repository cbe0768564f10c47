"""Process pools that stay safe once open3d, OpenCV or TBB have started threads in this process.

A forked child inherits those libraries' thread-pool state without their threads, and hangs in its first
parallel call (seen with open3d 0.19 and 0.20: ``remove_statistical_outlier`` in a child forked after
``import open3d``; ``cv2.setNumThreads`` in a child of a process that had run OpenCV). The workers are therefore
forked from multiprocessing's forkserver, a fresh process, and get their job once through ``initializer``.
"""
from __future__ import annotations

import multiprocessing as mp


def pool(workers: int, initializer=None, initargs: tuple = ()):
    """A ``multiprocessing.Pool`` of ``workers`` forkserver processes (deterministic work split is the caller's)."""
    return mp.get_context("forkserver").Pool(workers, initializer=initializer, initargs=initargs)
