"""A small store of the values last computed for exact keys (least recently used dropped first).

What a sweep recomputes for states that repeat part of the previous one — the classifier's
pattern search for an unchanged contact graph (:mod:`ase_bubbles.structures`), the force
Jacobian projected on the free basis for an unchanged J and transverse positions
(:mod:`ase_bubbles.protocol.stability`) — is kept here under a key of the exact bytes it depends on, so
a value found is the one a fresh computation gives.
"""


class Recent:
    """The values of the last ``size`` keys (``size`` ≥ 1); a value must not be None."""

    def __init__(self, size):
        if int(size) != size or size < 1:
            raise ValueError(f"size must be an integer >= 1, got {size!r}")
        self.size = int(size)
        self._values = {}

    def get(self, key, make):
        """The value kept for ``key``, else ``make()`` (kept, dropping the least recently used)."""
        value = self._values.pop(key, None)
        if value is None:
            value = make()
            if len(self._values) >= self.size:
                del self._values[next(iter(self._values))]
        self._values[key] = value
        return value

    def clear(self):
        self._values.clear()

    def __len__(self):
        return len(self._values)
