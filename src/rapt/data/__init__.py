"""Data layer: episodes, file formats, splits, normalisation and a synthetic system."""

from rapt.data.episodes import NOMINAL, Episode, Episodes
from rapt.data.normalize import Normalizer
from rapt.data.splits import split_episodes

__all__ = ["NOMINAL", "Episode", "Episodes", "Normalizer", "split_episodes"]
