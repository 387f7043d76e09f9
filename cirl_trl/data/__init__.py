"""Demonstration data: collection with the expert, and the memory-mapped data set."""

from cirl_trl.data.demos import DatasetError, DemoWriter, episode_split, load_demos, read_manifest

__all__ = ["DatasetError", "DemoWriter", "episode_split", "load_demos", "read_manifest"]
