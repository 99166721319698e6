"""``beacon_shadow`` reaches the antenna: every feature keeps the body off its footprint, so
the shadow is the footprint grown by ``HedgehogConfig.shadow_reach_m`` (0.3 m by default)."""

import dataclasses

import pytest
import shapely

from drivers.marvelmind.sim import TruePose
from raptor.bed import load_bed
from raptor.sim.config import with_bed_bounds
from raptor.sim.world import HedgehogConfig, SimWorld, WorldConfig

DUCT = "tests/sim/data/b1-shadow-duct.json"   # a 2.4 × 0.4 m duct across B1, shadowing


def world(tmp_path, **hedgehog) -> SimWorld:
    cfg = with_bed_bounds(dataclasses.replace(
        WorldConfig(), bed_file=DUCT, start=(0.3, 0.3, 0.0),
        hedgehog=HedgehogConfig(**hedgehog)))
    return SimWorld(cfg, tmp_path)


def test_where_the_body_may_be_the_antenna_is_shadowed_only_with_a_reach(tmp_path):
    bed = load_bed(DUCT)
    # the nearest the body's centre may come to the duct (beside it, along its long side)
    beside = (2.0, 0.8 - 0.2)
    assert shapely.Point(beside).distance(bed.shadows) == pytest.approx(0.2)
    assert not world(tmp_path, shadow_reach_m=0.0)._shadowed(TruePose(*beside))
    w = world(tmp_path)
    assert w.config.hedgehog.shadow_reach_m == 0.3
    assert w._shadowed(TruePose(*beside))
    assert w._shadowed(TruePose(2.0, 1.45))
    assert not w._shadowed(TruePose(2.0, 0.45))            # 0.35 m from the duct
    assert not w._shadowed(TruePose(0.3, 1.0))


def test_the_reach_is_checked():
    with pytest.raises(ValueError, match="shadow_reach_m"):
        HedgehogConfig(shadow_reach_m=-0.1)
