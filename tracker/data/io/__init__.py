"""Recordings: readers and writers that bring motion capture to the 15-joint body model.

* :class:`Sequence` - joint positions ``(T, 15, 3)`` in metres (Y up, pelvis = hip
  centre), fps, subject, action, name, source, known issues.
* :func:`load_sequence` - any supported file by suffix: Acclaim ``.amc`` (+ ``.asf``),
  ``.bvh``, Human3.6M ``.cdf`` (optional cdflib), ``.npz``.
* :func:`load_corpus` - a folder of subjects, driven by its ``index.csv`` when present.
* :func:`resample` - to a working rate (30 Hz) on the pose manifold.
* :func:`write_bvh`, :func:`save_npz`, :func:`convert`, :func:`describe`.
"""
from tracker.data.io.acclaim import TruncatedFrameWarning, find_asf, load_amc, read_amc, read_asf
from tracker.data.io.bvh import load_bvh, read_bvh, write_bvh
from tracker.data.io.cache import CacheWarning
from tracker.data.io.corpus import corpus_files, default_data_root, load_corpus
from tracker.data.io.h36m import load_h36m
from tracker.data.io.index import IndexEntry, read_index
from tracker.data.io.load import SUFFIXES, convert, load_sequence
from tracker.data.io.npz import load_npz, save_npz
from tracker.data.io.resample import WORKING_FPS, resample
from tracker.data.io.sequence import Sequence, describe

__all__ = [
    "Sequence", "describe",
    "load_sequence", "load_corpus", "corpus_files", "default_data_root", "convert", "SUFFIXES",
    "load_amc", "read_asf", "read_amc", "find_asf", "TruncatedFrameWarning",
    "load_bvh", "read_bvh", "write_bvh",
    "load_h36m", "load_npz", "save_npz",
    "resample", "WORKING_FPS",
    "read_index", "IndexEntry", "CacheWarning",
]
