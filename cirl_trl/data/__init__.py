"""Demonstration data: collection with the expert, and the memory-mapped data set."""

from cirl_trl.data.demos import DemoWriter, episode_split, load_demos, read_manifest

__all__ = ["DemoWriter", "episode_split", "load_demos", "read_manifest"]
