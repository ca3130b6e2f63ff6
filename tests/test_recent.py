"""The store of recently computed values (ase_bubbles.recent.Recent): exact keys, least recently used dropped."""

import pytest

from ase_bubbles.recent import Recent


def test_a_kept_value_is_returned_without_recomputing_and_the_least_recently_used_goes_first():
    made = []

    def make(key):
        def compute():
            made.append(key)
            return f"value of {key}"
        return compute

    store = Recent(2)
    assert store.get("a", make("a")) == "value of a"
    assert store.get("b", make("b")) == "value of b"
    assert store.get("a", make("a")) == "value of a"  # kept: not made again, and now the most recent
    assert made == ["a", "b"]
    store.get("c", make("c"))  # drops b, the least recently used
    assert len(store) == 2
    store.get("a", make("a"))
    store.get("b", make("b"))
    assert made == ["a", "b", "c", "b"]
    store.clear()
    assert len(store) == 0


@pytest.mark.parametrize("size", [0, -1, 1.5])
def test_the_size_must_be_a_positive_integer(size):
    with pytest.raises(ValueError, match="size"):
        Recent(size)
