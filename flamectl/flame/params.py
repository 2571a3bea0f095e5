"""Fit parameters of the online flame estimation, with physically motivated defaults.

Defaults are chosen from the hardware (Lepton 3.5, f ≈ 150 px, 160×120; the body camera 0.4–1 m from
the flame, the end-effector camera 5–12 cm from the nozzle; a hand-held-size propane burner head) and
from the paper's text, never tuned to a particular data set.
"""

from __future__ import annotations

from dataclasses import dataclass, fields, replace
from typing import Any

from flamectl.errors import ConfigError


@dataclass(frozen=True)
class FitParams:
    """Parameters of :func:`flamectl.flame.fit_frame`. Lengths in metres, angles in degrees.

    Attributes
    ----------
    d_m : float
        Two-view surface points: maximum distance between the two back-projected boundary rays
        (the paper's ``d``, "analogous to the voxel size"). 0.01 m ≈ 1.5–3 pixel footprints at the
        body camera's 0.4–1 m working range (f ≈ 150 px → 3–7 mm per pixel) plus calibration error.
    theta_deg : float
        Two-view surface points: minimum angle between the rays (the paper's ``θ``). Depth error
        grows as 1/sin θ; 10° keeps it below ~6× the ray gap.
    gamma_deg : float
        Single-view surface points: minimum angle between a boundary ray and the centre-curve
        tangent (the paper's ``γ``). At 45° the position along the curve is no more uncertain than
        the width itself; the end-effector camera, which looks along the flame, is mostly rejected.
    burner_radius_m, burner_length_m : float
        The burner head behind the nozzle (a cylinder of this radius from z = −length to z = 0 in
        {H}). It is hot and above threshold in the end-effector view but is not flame: its
        silhouette (dilated by ``burner_margin_px``) is ignored everywhere. 15 mm × 100 mm is a
        common propane torch head (25–35 mm diameter).
    burner_margin_px : int
        Dilation of the burner mask for calibration error and the head's warm halo.
    neck_gap_px : int
        Silhouette pieces closer than this to the flame's component are kept (a cooler neck can
        split the flame); farther pieces (a hot spot on the ground) are dropped.
    min_component_px : int
        Pieces smaller than this are noise.
    n_samples : int
        Centre-curve samples of the output tube (``center``/``radius`` have this many points).
    n_search_samples : int
        Samples of the tube rendered during the search (coarser, for speed).
    n_width_knots : int
        Width values refined jointly with the curve (knots at equal arc-length fractions).
    max_boundary_points : int
        Boundary points per view used for surface points (evenly subsampled).
    max_gp_points : int
        Surface-point widths used by the GP (evenly subsampled along the curve; Cholesky is O(N³)).
    start_radius_m : float
        Constant radius of the start tubes (a typical propane torch flame, 1.8 cm); the search
        rescales it first.
    gp_signal_std_m, gp_noise_std_m : float
        Thin-plate GP prior standard deviation of the width about its mean (1.5 cm: torch flames are
        1–5 cm in radius) and observation noise of a surface-point width (3 mm ≈ one pixel
        footprint).
    gp_support : float
        Thin-plate kernel support R as a multiple of the curve length (must be ≥ 1).
    min_radius_m, max_radius_m : float
        Bounds on the cross-section radius.
    min_length_m, max_length_m : float
        Bounds on the centre-curve length (a torch flame is 0.1–1 m long).
    max_evals : int
        Objective evaluations allowed in the refinement (a hard latency cap).
    tol_m : float
        The search stops when its step on the curve parameters is below this.
    n_depth_starts : int
        Starts along the side view's tip ray (the multi-start of the staged search), scored in
        one batch; they are not counted in ``max_evals``. More starts find noiseless synthetic
        optima more often (24: every synthetic case of the tests within 6 mm at the default
        budget) but, on the simulator's flames, more often an over-long flame whose extra depth
        along the side camera's line of sight costs almost no pixels; 5 is the default.
    polish_evals : int
        Final compass-search evaluations on a finer tube (``n_polish_samples`` balls).
    n_polish_samples : int
        Tube samples during the polish.
    n_alternations : int
        Rounds of (GP widths from surface points on the current curve → tip search with that
        profile) between the coarse search and the joint refinement.
    objective : str
        Name of the refinement objective (see :data:`flamectl.flame.objective.OBJECTIVES`).
    cap_tip : bool
        Close the fitted tube with a cap point (:meth:`flamectl.flame.FlameModel.from_curve`):
        its last centre point is where its volume ends (the flame's tip) instead of one tip
        radius short of it; it needs a converged search (``max_evals=400``,
        ``polish_evals=100``: flamectl's simulator, 4 sessions × 16 frames, 3-D IoU 0.509 →
        0.546, tip 3.5 → 3.2 cm). Off by default, with the default budget: the Quick-start trials
        (``run-trial --trials 5``) with both gave mean precision 93.6 % / offset 1.54 cm against
        96.8 % / 1.72 cm (lower precision), with the budget alone 88.3 % / 2.69 cm and one aim
        abort, with the cap alone 98.8 % / 1.89 cm (larger offset).
    fuse_cap_tip : bool
        Close the *fused* burn fit's tube with a cap point (as ``cap_tip`` does for a frame's fit,
        :func:`flamectl.flame.fuse.fit_burn`): the fused record's last centre point is where
        its volume ends, the burn's flame tip; the volume is unchanged. The joint fit over a
        burn's frames ends in a blunt, wide tip (the frames' tips flicker along the flame), so
        without the cap its last centre point lies a tip radius short of the flame's end.
        flamectl's simulator, 21 burns of 10–12 frames (seeds 2–12, light and strong wind),
        against the burn's median flame: tip 3.40 → 2.26 cm, signed error along the flame
        −2.37 → −0.11 cm, 3-D IoU 0.534 either way; flame-burst-sample (checked) 0.541 / 5.5 cm
        either way. Off by default: it applies to the ``flame-fit --fuse`` records and the mission's
        fused estimate (which :func:`flamectl.mission.flame_estimate.continued` then carries to
        the frames' length), and the aims were set with the uncapped tip. Quick-start trials
        (``run-trial --trials 5``) 97.5 % / 1.65 cm against 97.2 % / 1.71 cm without, but the
        default plots (``run-plot``, seeds 0–2 light, person check on) fell to precision
        90.8 / 88.8 / 81.2 % and 32 s per weed, against 92.6 / (stopped) / 91.3 % and 27.6–28.5 s
        without. ``cap_tip`` caps both.
    fuse_tip_closure : float
        Close the fused burn fit's tip over this last fraction of its reach
        (:func:`flamectl.flame.closure.close_tip`; 0: off, the default): the joint fit's tube
        ends in a hemisphere as wide as its last knot, where a flame's isotherm closes as a
        paraboloid. 0.25 is the value to use: the true threshold radius of flamectl's simulator
        peaks at 0.73 (mean; median 0.75) of the flame's length (90 frames, seeds 3–11, light
        and strong wind) and closes after it. It keeps the fused volume's reach, so the last
        centre point moves to where the volume ends (as ``fuse_cap_tip``, which is then moot).
        Against each burn's median flame, 0.25: flamectl's simulator (9 burns of 10 frames)
        3-D IoU 0.496 → 0.510, tip 4.0 → 2.7 cm; flame-burst-sample (checked, not tuned)
        0.541 → 0.562, 5.5 → 5.6 cm. Opt-in because the mission's aim did not gain: Quick-start
        trials (``run-trial --trials 5``) 97.0 % / 1.75 cm against 97.2 % / 1.71 cm without
        (per trial 96.3 / 97.9 / 99.6 / 95.6 / 95.9 %, 3.40 / 0.82 / 0.47 / 3.05 / 1.00 cm): the
        mission carries the fused flame to the frames' length (``continued``), so the closure
        only narrows its end, where the aim was set with the blunt tip.
    depth_scan_evals : int
        Evaluations of the line search of the tip's depth along the side camera's ray after the
        polish (:mod:`flamectl.flame.depth`); 0: off (the default). 16 (two batches of 8, with
        ``depth_prior_bend=0.27``) costs ~12 % more evaluations per fit; flamectl's simulator
        (4 sessions × 16 frames): 3-D IoU 0.509 → 0.515, tip 3.72 → 3.52 cm; flame-sample
        (checked, not tuned): 0.390 → 0.404, 6.7 → 6.6 cm. Opt-in because the Quick-start
        trials did not confirm it: ``run-trial --trials 5`` 93.9 % / 1.90 cm against 96.8 % /
        1.72 cm without; ``--trials 10 --seed 20`` (5 completed in both; trials 6–10 end in an
        ignition lockout either way) 81.5 % / 2.83 cm against 79.5 % / 3.41 cm.
    depth_scan_m : float
        Half-width of that scan (m of depth at the tip): 0.10 m, a 25° bend of a 0.25 m flame.
    depth_prior_bend : float
        Standard deviation of the prior on the flame's bend out of the side camera's side-on
        plane, as tan(angle) (offset of the tip / its distance from the nozzle): 0.27 ≈ 15°, a
        jet bent by a cross-wind of about a quarter of its exit speed; 0: no prior.
    """

    d_m: float = 0.01
    theta_deg: float = 10.0
    gamma_deg: float = 45.0
    burner_radius_m: float = 0.015
    burner_length_m: float = 0.10
    burner_margin_px: int = 1
    neck_gap_px: int = 4
    min_component_px: int = 3
    n_samples: int = 24
    n_search_samples: int = 6
    n_width_knots: int = 5
    max_boundary_points: int = 120
    max_gp_points: int = 120
    start_radius_m: float = 0.018
    gp_signal_std_m: float = 0.015
    gp_noise_std_m: float = 0.003
    gp_support: float = 1.25
    min_radius_m: float = 0.002
    max_radius_m: float = 0.15
    min_length_m: float = 0.03
    max_length_m: float = 1.5
    max_evals: int = 80
    tol_m: float = 0.002
    n_depth_starts: int = 5
    n_alternations: int = 1
    polish_evals: int = 20
    n_polish_samples: int = 14
    objective: str = "iou"
    cap_tip: bool = False
    fuse_cap_tip: bool = False
    fuse_tip_closure: float = 0.0
    depth_scan_evals: int = 0
    depth_scan_m: float = 0.10
    depth_prior_bend: float = 0.27

    def __post_init__(self) -> None:
        positive = (
            "d_m",
            "burner_radius_m",
            "gp_signal_std_m",
            "gp_noise_std_m",
            "tol_m",
            "depth_scan_m",
        )
        for name in positive:
            if not getattr(self, name) > 0:
                msg = f"flame_fit.{name}: must be positive, got {getattr(self, name)!r}"
                raise ConfigError(msg)
        if not 0 <= self.theta_deg < 90 or not 0 <= self.gamma_deg < 90:
            msg = "flame_fit.theta_deg and gamma_deg must be in [0, 90)"
            raise ConfigError(msg)
        if (
            min(self.n_samples, self.n_search_samples, self.n_width_knots, self.n_polish_samples)
            < 2
        ):
            msg = (
                "flame_fit: n_samples, n_search_samples, n_polish_samples and n_width_knots "
                "must be >= 2"
            )
            raise ConfigError(msg)
        if self.depth_scan_evals < 0:
            msg = f"flame_fit.depth_scan_evals: must be >= 0, got {self.depth_scan_evals}"
            raise ConfigError(msg)
        if not 0 <= self.fuse_tip_closure < 1:
            msg = f"flame_fit.fuse_tip_closure: must be in [0, 1), got {self.fuse_tip_closure}"
            raise ConfigError(msg)
        if self.depth_prior_bend < 0:
            msg = f"flame_fit.depth_prior_bend: must be >= 0, got {self.depth_prior_bend}"
            raise ConfigError(msg)
        if self.gp_support < 1:
            msg = f"flame_fit.gp_support: must be >= 1, got {self.gp_support}"
            raise ConfigError(msg)
        if not 0 < self.min_radius_m < self.max_radius_m:
            msg = "flame_fit: need 0 < min_radius_m < max_radius_m"
            raise ConfigError(msg)
        if not 0 < self.min_length_m < self.max_length_m:
            msg = "flame_fit: need 0 < min_length_m < max_length_m"
            raise ConfigError(msg)

    def with_overrides(self, **kw: Any) -> FitParams:
        """A copy with some fields replaced; unknown names raise ConfigError."""
        known = {f.name for f in fields(self)}
        bad = sorted(set(kw) - known)
        if bad:
            msg = f"flame_fit: unknown parameter(s) {', '.join(bad)}"
            raise ConfigError(msg)
        return replace(self, **kw)
