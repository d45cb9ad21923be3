"""Test helper: equality of episodes.csv rows where NaN (a step metric without steps) equals NaN."""

import math


def same_rows(a: list[dict], b: list[dict]) -> bool:
    """Rows equal key by key and value by value, NaN equal to NaN (``==`` on dicts would say NaN != NaN)."""

    def same(x, y) -> bool:
        return (isinstance(x, float) and isinstance(y, float) and math.isnan(x) and math.isnan(y)) or x == y

    return len(a) == len(b) and all(
        r.keys() == s.keys() and all(same(r[k], s[k]) for k in r) for r, s in zip(a, b, strict=True)
    )
