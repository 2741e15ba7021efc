"""Wording shared by the printed summaries."""

from __future__ import annotations


def plural(n: int, word: str, many: str | None = None) -> str:
    """``n`` and ``word``, pluralised unless ``n`` is 1: ``plural(1, "piece")`` is "1 piece"; ``many`` for
    irregular plurals (``plural(2, "switch", "switches")``)."""
    return f"{n} {word if n == 1 else many or word + 's'}"
