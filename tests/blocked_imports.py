"""A prelude for ``python -c`` subprocesses in the tests: it makes ``train``, torch,
Stable-Baselines3 and Ray unimportable, so that what follows proves it runs with
``drubble_gym`` and numpy alone."""

BLOCKED = """
import importlib.abc, sys
class Block(importlib.abc.MetaPathFinder):
    def find_spec(self, name, path=None, target=None):
        if name.split(".")[0] in {"train", "torch", "stable_baselines3", "ray"}:
            raise ImportError(f"{name} is blocked in this test")
        return None
sys.meta_path.insert(0, Block())
"""
