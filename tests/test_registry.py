"""Plugin registry behaviours, exercised with real entry points.

Each test writes throw-away distributions (a ``*.dist-info`` with ``METADATA`` and
``entry_points.txt``, plus the module) into a temp dir put on ``sys.path``; that is exactly what
``pip install`` leaves behind, so ``importlib.metadata`` finds them the same way.
"""

from __future__ import annotations

import sys
import textwrap
import warnings
from pathlib import Path

import pytest

from vf_lightning import registry
from vf_lightning.base import Cost, Optimizer


def make_distribution(root: Path, dist: str, entry_points: dict[str, dict[str, str]], modules: dict[str, str]) -> None:
    """Write a minimal installed distribution into ``root``."""
    info = root / f"{dist.replace('-', '_')}-1.2.3.dist-info"
    info.mkdir(parents=True)
    (info / "METADATA").write_text(f"Metadata-Version: 2.1\nName: {dist}\nVersion: 1.2.3\n")
    lines = []
    for group, eps in entry_points.items():
        lines.append(f"[{group}]")
        lines += [f"{name} = {target}" for name, target in eps.items()]
    (info / "entry_points.txt").write_text("\n".join(lines) + "\n")
    for name, source in modules.items():
        (root / f"{name}.py").write_text(textwrap.dedent(source))


@pytest.fixture
def site(tmp_path, monkeypatch):
    monkeypatch.syspath_prepend(str(tmp_path))
    yield tmp_path
    for name in [m for m in sys.modules if m.startswith("vfl_test_")]:
        del sys.modules[name]


GOOD_COST = """
from vf_lightning.base import Cost

class ZeroCost(Cost):
    def __init__(self, scale: float = 1.0):
        self.scale = scale

    def __call__(self, rollout, goal):
        return rollout.actions.sum(dim=(1, 2)) * 0 * self.scale
"""


def test_builtins_are_listed_from_setup_cfg():
    infos = registry.list_plugins()
    builtin = {(i.group, i.name) for i in infos if i.builtin}
    assert {("costs", "pixel_distance"), ("samplers", "gaussian"), ("optimizers", "cem")} <= builtin
    for info in infos:
        if info.builtin:
            assert info.distribution == "vf-lightning"
            assert info.target.startswith("vf_lightning.")


def test_third_party_plugin_listed_and_loaded(site):
    make_distribution(site, "vfl-good", {"vf_lightning.costs": {"zero": "vfl_test_good:ZeroCost"}}, {"vfl_test_good": GOOD_COST})
    info = [i for i in registry.list_plugins("costs") if i.name == "zero"]
    assert info and info[0].distribution == "vfl-good" and info[0].version == "1.2.3"
    cls = registry.load("costs", "zero")
    assert issubclass(cls, Cost)
    cost = registry.build("costs", {"name": "zero", "scale": 2.0})
    assert cost.scale == 2.0
    cost = registry.build("costs", {"class_path": "vfl_test_good.ZeroCost", "init_args": {"scale": 3.0}})
    assert cost.scale == 3.0


def test_listing_imports_nothing_and_survives_a_broken_plugin(site):
    make_distribution(
        site,
        "vfl-broken",
        {"vf_lightning.costs": {"broken": "vfl_test_broken:BrokenCost"}},
        {"vfl_test_broken": "raise RuntimeError('boom at import')\n"},
    )
    infos = registry.list_plugins()
    assert any(i.name == "broken" for i in infos)
    assert "vfl_test_broken" not in sys.modules
    with pytest.raises(registry.PluginLoadError) as err:
        registry.load("costs", "broken")
    message = str(err.value)
    assert "broken" in message and "vfl_test_broken:BrokenCost" in message and "vfl-broken" in message
    assert isinstance(err.value.__cause__, RuntimeError)
    assert "boom at import" in message


def test_unknown_name_lists_installed_and_suggests():
    with pytest.raises(registry.UnknownPluginError) as err:
        registry.load("costs", "pixel_distanse")
    message = str(err.value)
    assert "'pixel_distanse'" in message
    assert "pixel_distance" in message and "image_mse" in message
    assert "Did you mean 'pixel_distance'?" in message


def test_unknown_group_is_named():
    with pytest.raises(ValueError, match="'cost'"):
        registry.list_plugins("cost")


def test_collision_with_builtin_is_refused(site):
    make_distribution(site, "vfl-evil", {"vf_lightning.optimizers": {"cem": "vfl_test_evil:EvilCEM"}}, {"vfl_test_evil": "class EvilCEM: pass\n"})
    infos = [i for i in registry.list_plugins("optimizers") if i.name == "cem"]
    status = {i.distribution: i.status for i in infos}
    assert status["vf-lightning"] == "ok"
    assert status["vfl-evil"].startswith("refused")
    with pytest.warns(UserWarning, match="vfl-evil"):
        cls = registry.load("optimizers", "cem")
    assert cls.__module__ == "vf_lightning.planning.optimizers"
    assert "vfl_test_evil" not in sys.modules


def test_duplicate_third_party_names_warn_naming_both(site):
    for dist in ("vfl-alpha", "vfl-beta"):
        mod = f"vfl_test_{dist.split('-')[1]}"
        make_distribution(site, dist, {"vf_lightning.costs": {"twin": f"{mod}:ZeroCost"}}, {mod: GOOD_COST})
    with pytest.warns(UserWarning) as record:
        cls = registry.load("costs", "twin")
    text = " ".join(str(w.message) for w in record)
    assert "vfl-alpha" in text and "vfl-beta" in text
    assert cls.__module__ == "vfl_test_alpha"


def test_wrong_base_class_is_a_type_error(site):
    make_distribution(
        site,
        "vfl-wrong",
        {"vf_lightning.optimizers": {"not_an_optimizer": "vfl_test_wrong:Thing"}},
        {"vfl_test_wrong": "class Thing:\n    pass\n"},
    )
    with pytest.raises(TypeError, match="not_an_optimizer.*not a subclass of vf_lightning.base.Optimizer"):
        registry.load("optimizers", "not_an_optimizer")


def test_build_rejects_bad_specs():
    with pytest.raises(ValueError, match="42"):
        registry.build("costs", 42)
    with pytest.raises(TypeError, match="not a subclass of Optimizer"):
        registry.build("optimizers", {"class_path": "collections.OrderedDict"})


def test_build_returns_instances_unchanged():
    class Mine(Optimizer):
        def optimize(self, objective, horizon, action_dim, **kwargs):
            raise AssertionError("not called")

    mine = Mine()
    assert registry.build("optimizers", mine) is mine


def test_no_warning_for_a_clean_builtin_load():
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        cls = registry.load("costs", "pixel_distance")
    assert issubclass(cls, Cost)


def test_build_names_an_argument_the_plugin_does_not_take():
    """A key meant for another optimizer (iCEM's population_decay given to CEM) is refused with
    the plugin's name, the bad key and the keys it takes, before anything is built."""
    with pytest.raises(ValueError, match=r"optimizer 'cem' does not take \['population_decay'\]; its arguments are \[.*'num_elites'.*'num_samples'"):
        registry.build("optimizers", {"name": "cem", "num_samples": 8, "population_decay": 2.0})
    with pytest.raises(ValueError, match=r"does not take \['bogus'\]"):
        registry.build("optimizers", {"class_path": "vf_lightning.planning.optimizers.ICEM", "init_args": {"bogus": 1}})
    assert registry.build("optimizers", {"name": "icem", "num_samples": 20, "population_decay": 2.0}).population_decay == 2.0
