"""The planner's per-scene caches (scene files, collision checkers, validation results, the index's verdicts):
least recently used first, the last MAX_SCENES kept."""

from __future__ import annotations

from collections import OrderedDict

__all__ = ["MAX_SCENES", "cached", "Validity"]

#: Scenes whose collision checkers and validation results are kept (least recently used dropped).
MAX_SCENES = 32


class Validity(dict):
    """A scene's {primitive: collision-free?} (entries are added, never changed), with its blocked ones listed
    once for every query in the scene (a prepared scene's hold hundreds)."""

    _listed = (-1, [])

    def blocked(self) -> list:
        n, out = self._listed
        if n != len(self):
            out = [pid for pid, ok in list(self.items()) if not ok]
            self._listed = (len(self), out)
        return out


def cached(cache: OrderedDict, key, make):
    """``cache[key]``, made by ``make()`` when missing; the least recently used entries beyond MAX_SCENES
    are dropped. Shared between threads without a lock: a race may make an entry twice (caches of
    idempotent results) or evict one another thread still holds (it keeps its reference)."""
    value = cache.get(key)
    if value is None:
        value = cache[key] = make()
        while len(cache) > MAX_SCENES:
            try:
                cache.popitem(last=False)
            except KeyError:  # emptied by another thread meanwhile
                break
    else:
        try:
            cache.move_to_end(key)
        except KeyError:  # evicted by another thread meanwhile
            pass
    return value
