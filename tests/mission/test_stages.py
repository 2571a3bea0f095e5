"""Each mission stage against a small fake context (no simulated trial): the hand-off records, the
choices a stage makes from the previous stage's record, and what it emits.

The fake context is a real :class:`StageContext` over a real trial folder and the default config,
with a stand-in robot (only the attributes a stage reads) and no torch; the stage functions a
stage calls out to (burning, measuring, planning) are replaced per test where needed.
"""

from __future__ import annotations

from pathlib import Path
from types import SimpleNamespace
from typing import Any

import numpy as np
import pytest

from flamectl.config import load_config
from flamectl.flame.params import FitParams
from flamectl.flame.tube import Tube
from flamectl.hardware.interfaces import Pose2D
from flamectl.mission import approach, flaming, sighting, trial, verification
from flamectl.mission.closeup import Closeup
from flamectl.mission.context import NotATarget, RunCache, StageContext, StageError
from flamectl.mission.detect import Detection
from flamectl.mission.flame_estimate import FlameEstimate
from flamectl.mission.flaming_plan import FlamingPlan
from flamectl.mission.localize import PlantLocation, SceneLocation
from flamectl.mission.survey import Survey, Target
from flamectl.mission.trialdir import TrialDir
from flamectl.mission.verify import VerifyResult


def plant(x: float, y: float, top_m: float = 0.05, r: float = 0.04, bbox=None) -> PlantLocation:
    det = Detection(bbox or (100.0, 100.0, 140.0, 140.0), 0.9)
    return PlantLocation(det, np.array([x, y, top_m]), r, 0.5, np.zeros((1, 2)))


class FakeBase:
    def __init__(self) -> None:
        self.T = np.eye(4)
        self.T[2, 3] = 0.5

    def T_odom_body(self) -> np.ndarray:
        return self.T

    def pose(self) -> Pose2D:
        return Pose2D(0.0, 0.0, 0.0)


@pytest.fixture
def weeds() -> list[PlantLocation | None]:
    """What the stages told the runner about the weed the trial is on."""
    return []


@pytest.fixture
def ctx(tmp_path: Path, weeds: list[PlantLocation | None]) -> StageContext:
    config = load_config(None)
    arm_on_body = np.eye(4)
    arm_on_body[0, 3] = 0.3
    robot: Any = SimpleNamespace(
        base=FakeBase(), extrinsics={"T_body_arm": arm_on_body}, thermal={}, sim=None
    )
    td = TrialDir(tmp_path / "trial-001", 1)
    return StageContext(
        robot,
        config,
        td,
        torch=None,  # type: ignore[arg-type]  # no stage here lights the torch
        detector=SimpleNamespace(name="fake"),  # type: ignore[arg-type]
        fit_params=FitParams(),
        cache=RunCache(),
        on_weed=weeds.append,
    )


def flame(drop_m: float = 0.2) -> FlameEstimate:
    center = np.linspace([0.0, 0.0, 0.0], [0.02, 0.0, -drop_m], 8)
    return FlameEstimate(center, np.full(8, 0.01), ((center, np.full(8, 0.01)),), "flame_fit")


def closeup(weed: PlantLocation, clear: bool = True) -> Closeup:
    frame: Any = SimpleNamespace(intrinsics=None)
    return Closeup(weed, (), 0.0, np.zeros(6), frame, np.eye(4), clear)


# -- survey -----------------------------------------------------------------------------------
def test_survey_picks_the_nearest_weed_not_tall_not_tiny_not_excluded(ctx: StageContext) -> None:
    s = Survey(ctx)
    near, far = plant(0.5, 0.0), plant(0.9, 0.0)
    tall, tiny = plant(0.3, 0.0, top_m=0.5), plant(0.35, 0.0, r=0.001)
    scene = SceneLocation([far, tall, near, tiny], 0.0, np.eye(4), (480, 640))
    cam: Any = object()
    t = s.pick_target(scene, cam)
    assert t.plant is near and t.scene is scene and t.rgbd_camera is cam and t.ground_z == 0.0
    # rejected by the close-up: the plant and what the close-up located as it are never picked again
    s.reject(t, NotATarget("a crop", ground_z=0.01, located=(plant(0.51, 0.0),)))
    assert ctx.ev.of("target_rejected")[0]["reason"] == "a crop"
    assert s.ground_z == 0.01
    s.all_plants = [far, near]
    t2 = s.next_target(t)
    assert t2.plant is far and t2.ground_z == 0.01 and t2.rgbd_camera is cam


def test_survey_refuses_a_scene_of_crops(ctx: StageContext) -> None:
    rows = [plant(0.5 + 0.15 * k, 0.0, top_m=0.3) for k in range(4)]
    with pytest.raises(StageError, match="none a flaming target"):
        Survey(ctx).targets(SceneLocation(rows, 0.0, np.eye(4), (480, 640)))


# -- approach ---------------------------------------------------------------------------------
def test_nozzle_target_offsets_the_nozzle_by_where_the_heat_lands(ctx: StageContext) -> None:
    fl = flame()
    weed = plant(1.0, 0.2)
    h = approach.flaming_height(ctx, fl, 0.05, 0.0)
    assert h is not None
    # the sweet spot at that flaming height is known already (no IK in this test)
    want = round(h / 0.02) * 0.02
    ctx.cache.reach_m[(0.5, want)] = 0.55
    ctx.cache.reach_height_m[(0.5, want)] = 0.3
    aim_xy, h2 = approach.nozzle_target(ctx, fl, weed, 0.0)
    assert h2 == h
    # the flame drifts +x: the nozzle stands back in -x of the weed, not sideways
    assert aim_xy[0] < 0.99 and abs(aim_xy[1] - 0.2) < 5e-3
    assert not ctx.ev.of("workspace")  # from the run cache


def test_flaming_height_puts_the_tip_past_the_weed_top(ctx: StageContext) -> None:
    m = ctx.m
    short, long = (
        approach.flaming_height(ctx, flame(0.1), 0.05, 0.0),
        approach.flaming_height(ctx, flame(0.2), 0.05, 0.0),
    )
    assert short is not None and long is not None
    assert long - short == pytest.approx(0.1 * (1 + m.flame_extension), rel=0.05)


def test_approach_walks_again_until_the_nozzle_target_is_at_the_sweet_spot(
    ctx: StageContext, monkeypatch: pytest.MonkeyPatch
) -> None:
    """The close-up's weed is where the next walk aims; the last close-up is the hand-off; a plant
    rejected on a later close-up carries the weeds located before it (never picked again)."""
    reach_m = 0.5
    # the nozzle target is the weed itself: at the sweet spot once it lies reach_m ahead of the arm
    weeds = [plant(1.0, 0.0), plant(0.8, 0.0), plant(0.8, 0.0)]
    walks: list[Any] = []
    seen: list[Any] = []

    def fake_closeup(ctx: StageContext, expect: Any, radius: float, ground_z: float, cam: Any):
        seen.append((np.asarray(expect).copy(), ground_z))
        return Closeup(weeds[len(seen) - 1], (), ground_z + 0.01, np.zeros(6), cam, np.eye(4), True)

    monkeypatch.setattr(approach, "take_closeup", fake_closeup)
    monkeypatch.setattr(
        approach, "nozzle_target", lambda ctx, fl, p, gz: (p.center_odom[:2].copy(), 0.3)
    )
    monkeypatch.setattr(approach, "nozzle_reach", lambda ctx, gz, h: (reach_m, 0.3))
    monkeypatch.setattr(
        approach, "plan_and_walk", lambda ctx, xy, plants, gz, h, unstowed=False: walks.append(xy)
    )
    first = plant(1.05, 0.0)
    target = Target(first, SceneLocation([first], 0.0, np.eye(4)), 0.0, object())  # type: ignore[arg-type]
    cu = approach.approach(ctx, target, flame())
    # 1st close-up: weed 1.0 − 0.3 (arm) = 0.7 ahead, off by 0.2 → walk; 2nd: 0.5 ahead → done
    assert cu.weed is weeds[1] and len(seen) == 2 and len(walks) == 2
    assert np.allclose(seen[1][0], [1.0, 0.0]) and seen[1][1] == pytest.approx(0.01)
    located = ctx.ev.of("weed_located")
    assert [e["off_sweet_spot_m"] for e in located] == [0.2, 0.0]

    def crop_on_second(ctx: StageContext, expect: Any, radius: float, ground_z: float, cam: Any):
        if seen:
            raise NotATarget("a crop", ground_z=0.02)
        return fake_closeup(ctx, expect, radius, ground_z, cam)

    seen.clear()
    monkeypatch.setattr(approach, "take_closeup", crop_on_second)
    with pytest.raises(NotATarget) as info:
        approach.approach(ctx, target, flame())
    assert info.value.located == (weeds[0],) and info.value.ground_z == 0.02


# -- trial: target replacement, refit ----------------------------------------------------------
def test_locate_replaces_a_rejected_target_and_gives_up_after_three(
    ctx: StageContext, weeds: list[PlantLocation | None], monkeypatch: pytest.MonkeyPatch
) -> None:
    tried: list[Target] = []

    def fake_approach(ctx: StageContext, target: Target, fl: FlameEstimate) -> Closeup:
        tried.append(target)
        if len(tried) < 3:
            raise NotATarget("a crop", 0.0)
        return closeup(target.plant)

    class FakeSurvey:
        def reject(self, target: Target, err: NotATarget) -> None:
            pass

        def next_target(self, target: Target) -> Target:
            return Target(plant(len(tried), 0.0), target.scene, 0.0, target.rgbd_camera)

    monkeypatch.setattr(trial, "approach", fake_approach)
    first = Target(plant(0.5, 0.0), SceneLocation([], 0.0, np.eye(4)), 0.0, object())  # type: ignore[arg-type]
    cu = trial.locate(ctx, FakeSurvey(), first, flame())  # type: ignore[arg-type]
    assert cu.weed is tried[2].plant and len({id(t) for t in tried}) == 3
    assert weeds == [None, None]  # an abort now reports no weed
    tried.clear()
    monkeypatch.setattr(trial, "approach", lambda *a: (_ for _ in ()).throw(NotATarget("x", 0.0)))
    with pytest.raises(NotATarget):
        trial.locate(ctx, FakeSurvey(), first, flame())  # type: ignore[arg-type]


def test_refit_keeps_the_first_estimate_when_it_fails(
    ctx: StageContext, monkeypatch: pytest.MonkeyPatch
) -> None:
    first = flame()

    def no_park(*a: object, **k: object) -> FlameEstimate:
        raise StageError("flame_fit: no safe parking pose")

    monkeypatch.setattr(trial, "estimate_flame", no_park)
    assert trial.refit(ctx, closeup(plant(1.0, 0.0)), first) is first
    assert ctx.ev.of("flame_update_skipped")[0]["reason"].startswith("flame_fit: no safe")


# -- sighting ---------------------------------------------------------------------------------
def _plan(fl: FlameEstimate, z_nozzle: float = 0.35) -> FlamingPlan:
    T = np.eye(4)
    T[:3, 3] = [1.0, 0.0, z_nozzle]
    aim: Any = SimpleNamespace(
        T_odom_nozzle=T, footprint_center=np.array([1.0, 0.0]), q=np.zeros(6), to_record=dict
    )
    return FlamingPlan(np.eye(3), fl.tube, aim, fl)


@pytest.fixture
def sighting_fakes(monkeypatch: pytest.MonkeyPatch) -> dict[str, Any]:
    """Burn, moves and measurement replaced; ``state`` says what the burn and measurement give."""
    state: dict[str, Any] = {"burn": SimpleNamespace(completed=True, burn_s=1.0), "hot": None}
    replanned: list[FlameEstimate] = []
    monkeypatch.setattr(sighting, "burn", lambda *a: state["burn"])
    monkeypatch.setattr(sighting, "move_to_plan", lambda *a: None)
    monkeypatch.setattr(sighting, "retreat", lambda *a: None)
    monkeypatch.setattr(sighting, "record_pairs", lambda *a: None)
    monkeypatch.setattr(
        sighting,
        "measure_hotspot",
        lambda *a: VerifyResult(0.9, 1.0, (1.0, 1.0), state["hot"], 10, 9, 330.0),
    )
    monkeypatch.setattr(
        sighting, "aim_target", lambda ctx, cu: SimpleNamespace(center=(1.0, 0.0, 0.05))
    )

    def replan(ctx: StageContext, cu: Closeup, fl: FlameEstimate) -> FlamingPlan:
        replanned.append(fl)
        return _plan(fl)

    monkeypatch.setattr(sighting, "plan_flaming", replan)
    state["replanned"] = replanned
    return state


def test_sighting_shifts_the_flame_by_the_measured_miss(
    ctx: StageContext, sighting_fakes: dict[str, Any]
) -> None:
    fl = flame()
    sighting_fakes["hot"] = (1.02, -0.01, 0.05)  # the heat landed 2 cm +x, 1 cm -y of the plan
    plan, corrected = sighting.sight(ctx, closeup(plant(1.0, 0.0)), _plan(fl))
    assert corrected
    (new,) = sighting_fakes["replanned"]
    assert plan.flame is new and new.stage == "sighting" and new.good_fits == fl.good_fits
    # sheared: each point moved in proportion to its depth, by the whole miss at the weed's plane
    # (0.3 m below the nozzle); the nozzle end stays put
    share = -fl.center_rel[:, 2] / (0.35 - 0.05)
    assert new.center_rel[:, :2] - fl.center_rel[:, :2] == pytest.approx(
        share[:, None] * [0.02, -0.01]
    )
    assert np.array_equal(new.center_rel[0], fl.center_rel[0])
    assert ctx.ev.of("sighting")[0]["miss_m"] == [0.02, -0.01]


@pytest.mark.parametrize(
    ("burn", "hot", "reason"),
    [
        (SimpleNamespace(completed=False, burn_s=0.2), None, "ended early"),
        (SimpleNamespace(completed=True, burn_s=1.0), None, "no hot spot"),
        (SimpleNamespace(completed=True, burn_s=1.0), (1.5, 0.0, 0.05), "max_sighting_shift_m"),
    ],
)
def test_an_untrusted_sighting_keeps_the_plan(
    ctx: StageContext, sighting_fakes: dict[str, Any], burn: Any, hot: Any, reason: str
) -> None:
    sighting_fakes.update(burn=burn, hot=hot)
    first = _plan(flame())
    plan, corrected = sighting.sight(ctx, closeup(plant(1.0, 0.0)), first)
    assert plan is first and not corrected and not sighting_fakes["replanned"]
    assert reason in ctx.ev.of("sighting")[0]["reason"]


# -- flaming (dwell) ----------------------------------------------------------------------------
def test_dwell_burns_again_after_an_early_end_up_to_the_dwell_time(
    ctx: StageContext, monkeypatch: pytest.MonkeyPatch
) -> None:
    burns = [
        SimpleNamespace(completed=False, burn_s=1.0),
        SimpleNamespace(completed=True, burn_s=9),
    ]
    asked: list[float] = []
    grounds: list[object] = []

    def burn(ctx: StageContext, s: float, cb: object, ground: object = None) -> SimpleNamespace:
        asked.append(s)
        grounds.append(ground)
        return burns.pop(0)

    monkeypatch.setattr(flaming, "burn", burn)
    monkeypatch.setattr(flaming, "move_to_plan", lambda *a: None)
    monkeypatch.setattr(flaming, "retreat", lambda *a: None)
    burned = flaming.dwell(ctx, _plan(flame()))
    dwell_s, max_s = ctx.m.dwell_s, ctx.config.safety.max_burn_s
    assert asked == [min(dwell_s, max_s), min(dwell_s - 1.0, max_s)]
    assert burned == 10.0
    # every burn tells the controller where the aimed flame meets the ground
    assert all(g is not None and np.shape(g) == (2,) for g in grounds)
    assert ctx.ev.of("burn_end")[0]["burn_s"] == 10.0


# -- verification -----------------------------------------------------------------------------
@pytest.mark.parametrize(
    ("precision", "match"), [(None, "no hot spot"), (0.0, "off the weed"), (0.8, None)]
)
def test_verify_record_or_a_clear_error(
    ctx: StageContext, monkeypatch: pytest.MonkeyPatch, precision: float | None, match: str | None
) -> None:
    vr = VerifyResult(precision, 1.234, (10.123, 20.456), (1.0, 2.0, 0.05), 10, 8, 330.0)
    monkeypatch.setattr(verification, "measure_hotspot", lambda *a: vr)
    cu = closeup(plant(1.0, 2.0, bbox=(1.111, 2.0, 3.0, 4.0)))
    if match:
        with pytest.raises(StageError, match=match):
            verification.verify(ctx, cu)
        return
    rec = verification.verify(ctx, cu).to_record()
    assert list(rec) == [
        "precision",
        "center_offset_cm",
        "weed_bbox",
        "hotspot_center",
        "weed_center_odom",
        "hotspot_center_odom",
    ]
    assert rec["weed_bbox"] == [1.11, 2.0, 3.0, 4.0] and rec["hotspot_center"] == [10.12, 20.46]
    assert ctx.ev.of("verified")[0]["precision"] == 0.8


def test_flame_estimate_record_in_a_rolled_nozzle() -> None:
    fl = flame()
    R = np.array([[0.0, -1.0, 0.0], [1.0, 0.0, 0.0], [0.0, 0.0, 1.0]])
    t = fl.in_nozzle(R)
    assert isinstance(t, Tube) and np.allclose(t.center @ R.T, fl.center_rel)
    assert fl.tube.length_m == pytest.approx(np.hypot(0.02, 0.2))


# -- flame estimate -------------------------------------------------------------------------------
def _fit_tube(length_m: float, tip_x: float = 0.0) -> Tube:
    s = np.linspace(0.0, 1.0, 8)[:, None]
    return Tube(s * np.array([[tip_x, 0.0, length_m]]), np.full(8, 0.01))


@pytest.fixture
def parked(ctx: StageContext, monkeypatch: pytest.MonkeyPatch) -> dict[str, Any]:
    """The parking burn replaced: the nozzle parked pointing down (rolled 90° about odom z); the
    fits of the burn's pairs are ``state["fits"]`` (tube, mean IoU), in that nozzle's {H}."""
    from flamectl.mission import flame_estimate
    from flamectl.mission.chain import Chain
    from flamectl.mission.estimate import PairFits

    state: dict[str, Any] = {"fits": []}
    T_arm_ee = np.eye(4)
    # {H} +Z down (odom −Z), {H} x along odom y: nozzle down, rolled
    T_arm_ee[:3, :3] = [[0.0, 1.0, 0.0], [1.0, 0.0, 0.0], [0.0, 0.0, -1.0]]
    ext = {"T_body_arm": np.eye(4), "T_ee_nozzle": np.eye(4)}
    chain = Chain(np.eye(4), T_arm_ee, ext)
    monkeypatch.setattr(StageContext, "chain", lambda self, q=None: chain)
    monkeypatch.setattr(StageContext, "arm_model", lambda self, T=None: None)
    monkeypatch.setattr(StageContext, "move_q", lambda self, q: None)
    monkeypatch.setattr(flame_estimate, "park_pose", lambda *a: (np.zeros(6), T_arm_ee))
    monkeypatch.setattr(flame_estimate, "burn", lambda *a: None)
    monkeypatch.setattr(flame_estimate, "record_pairs", lambda *a: None)

    def fake_fit(ctx: StageContext, pairs: Any, stage: str) -> PairFits:
        est = PairFits("arc")
        for k, (t, iou) in enumerate(state["fits"]):
            est.tubes.append(t)
            est.records.append(
                {"id": str(k), "center": t.center.tolist(), "score": {"cam0": {"iou": iou}}}
            )
        return est

    monkeypatch.setattr(flame_estimate, "fit", fake_fit)
    state["R_park"] = T_arm_ee[:3, :3]
    return state


def test_flame_estimate_keeps_plausible_fits_in_odom_axes_and_pools_the_previous(
    ctx: StageContext, parked: dict[str, Any]
) -> None:
    from flamectl.mission.flame_estimate import estimate_flame

    m = ctx.m
    good = _fit_tube(0.2, tip_x=0.03)
    parked["fits"] = [
        (good, m.min_fit_iou + 0.1),
        (_fit_tube(0.2, tip_x=0.5), m.min_fit_iou - 0.1),  # does not reproduce the views
        (_fit_tube(m.max_flame_length_m + 0.1), 0.99),  # implausibly long for the torch
    ]
    est = estimate_flame(ctx, "flame_fit", 0.0, ())
    assert len(est.good_fits) == 1 and est.stage == "flame_fit"
    # {H} → odom axes: the flame hangs down (−z) and its tip drift (+x in {H}) is odom +y
    assert est.center_rel[-1] == pytest.approx([0.0, 0.03, -0.2])
    assert ctx.ev.of("flame_fit_summary")[0]["n_good"] == 1
    # the refit pools with the first estimate's fits (the point-wise median of both)
    parked["fits"] = [(_fit_tube(0.3, tip_x=0.03), 0.99)]
    again = estimate_flame(ctx, "flame_update", 0.0, (), est)
    assert len(again.good_fits) == 2
    assert again.center_rel[-1] == pytest.approx([0.0, 0.03, -0.25])


def test_flame_estimate_without_a_plausible_fit_is_a_stage_error(
    ctx: StageContext, parked: dict[str, Any]
) -> None:
    from flamectl.mission.flame_estimate import estimate_flame

    parked["fits"] = [(_fit_tube(0.2), 0.0)]
    with pytest.raises(StageError, match="no fit reproduces the thermal views"):
        estimate_flame(ctx, "flame_fit", 0.0, ())
    parked["fits"] = []
    with pytest.raises(StageError, match="none fitted"):
        estimate_flame(ctx, "flame_fit", 0.0, ())
