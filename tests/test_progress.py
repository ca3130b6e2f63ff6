"""Progress bars say what is being done: the sweep's phases after its steps (transitions, bifurcations,
branches), the relax bar's total and target, a scene's "chain k of K".  tqdm is replaced by a recorder
of what each bar was told (a real bar is disabled off a terminal)."""

import numpy as np
import pytest

from ase_bubbles.protocol.sweep import sweep
from ase_bubbles.scene import (BubblesSpec, CapsSpec, ConfinementSpec, GravitySpec, ProtocolSpec, Scene,
                               run_scene)
from ase_bubbles.system import make_system


class Bar:
    """What a tqdm bar was told: its total, description, postfixes and count."""

    made = []

    def __init__(self, total=None, desc="", unit="it", **kwargs):
        self.total, self.desc, self.unit, self.n, self.postfixes, self.descriptions = total, desc, unit, 0, [], []
        Bar.made.append(self)

    def update(self, n=1):
        self.n += n

    def set_postfix(self, **kwargs):
        self.postfixes.append(kwargs)

    def set_postfix_str(self, text, refresh=True):
        self.postfixes.append(text)

    def set_description(self, text):
        self.descriptions.append(text)

    def close(self):
        pass

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        self.close()


@pytest.fixture
def bars(monkeypatch):
    import tqdm.auto

    Bar.made = []
    monkeypatch.setattr(tqdm.auto, "tqdm", Bar)
    return Bar.made


def test_the_sweep_bar_names_the_phases_after_its_steps(bars):
    sweep(make_system("soft", 6, 0.3), to=5.3, step=0.05, transition_tol=0.01, bifurcation_tol=1e-6,
          branches={"depth": 1}, progress=True)
    (bar,) = bars  # the branches' own sweeps show no bar
    assert bar.n == bar.total == len(np.arange(6.0, 5.3 - 1e-9, -0.05))  # every step counted
    phases = [p for p in bar.postfixes if isinstance(p, str)]
    assert phases == ["locating the transitions to 0.01 D", "locating the bifurcations to 1e-06 D",
                      "following the branches (depth 1, width 8)"]


def test_a_relaxation_bar_has_a_total_and_the_force_target(bars):
    # gravity along the axis: the evenly spaced start is no equilibrium, so the optimiser takes steps
    # (a symmetric start relaxes by the flow alone, which is no optimiser's step)
    scene = Scene(name="rest", bubbles=BubblesSpec(n=4, model="soft"), confinement=ConfinementSpec(trap=0.4),
                  caps=CapsSpec(length=3.6), gravity=GravitySpec(g=0.05, direction=[0.0, 0.0, -1.0]),
                  protocol=ProtocolSpec(kind="relax", fmax=1e-8, max_steps=300))
    run_scene(scene, progress=True)
    (bar,) = bars
    assert bar.total == 300 and bar.n >= 1
    assert bar.postfixes and bar.postfixes[0].endswith("-> fmax 1.0e-08")


def test_a_scene_with_several_sizes_counts_its_chains(bars):
    scene = Scene(name="three", bubbles=BubblesSpec(n=[4, 5, 6], model="soft"),
                  confinement=ConfinementSpec(trap=0.4), protocol=ProtocolSpec(kind="compress", to=3.8, step=0.1))
    run_scene(scene, progress=True)
    chains = [bar for bar in bars if bar.unit == "chain"]
    assert len(chains) == 1 and chains[0].n == 3
    assert chains[0].descriptions == [f"scene three: chain {k} of 3 (N = {n})" for k, n in ((1, 4), (2, 5), (3, 6))]
