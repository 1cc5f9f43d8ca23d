"""Configuration of the lidar cylinder detector (:mod:`twinslam.frontend.cylinders`): the
thresholds of each step of its pipeline and the beam noise model of its centre covariance."""

from __future__ import annotations

import math
from dataclasses import dataclass, fields

from twinslam.frontend.checks import require_nonnegative
from twinslam.frontend.errors import ConfigError


@dataclass(frozen=True, slots=True)
class DetectorConfig:
    """Thresholds of the cylinder detector; defaults suit a TurtleBot3 Burger's LDS-01 lidar
    (360 beams of 1 degree, 0.12-3.5 m, about 1 cm range noise) among cylinders of 3-25 cm
    radius.

    - ``min_range_m`` / ``max_range_m``: returns outside ``[max(min_range_m, scan.range_min),
      min(max_range_m, scan.range_max)]`` are dropped (LDS-01 specification: 0.12-3.5 m).
    - ``cluster_gap_m``: largest Euclidean distance between consecutive points of one cluster.
      At 3 m the 1-degree beams are 5.2 cm apart on a surface facing the sensor and about twice
      that at a cylinder's grazing edge; 0.15 m keeps a cylinder's points together (0.1 m split
      0.1 % of the simulated cylinders) while a depth step of more than 0.15 m to what lies
      behind separates them.  A cylinder closer than that to a wall merges with it and is lost.
    - ``max_missing_beams``: a cluster bridges at most this many consecutive beams without a
      valid return (a dropout on a dark or shiny surface); a longer run ends it.
    - ``min_points``: fewest points of a cluster that may become a cylinder; 4 leaves one degree
      of freedom over the three circle parameters.
    - ``chord_slack_m``: a cluster's end-to-end distance may exceed the largest diameter
      (``2 known_radius_m``, else ``2 max_radius_m``) by this much (noise on the two ends).
    - ``inscribed_angle_min_rad`` / ``inscribed_angle_max_rad``: accepted mean inscribed angle
      (Xavier et al.: 90-135 degrees); 80-140 degrees here, widened further by the noise slack
      below.  A straight wall gives 180 degrees.
    - ``inscribed_angle_std_max_rad``: largest spread of the inscribed angles beyond what
      range noise explains (Xavier et al.: 8.6 degrees at millimetre noise; 15 degrees here).
    - ``inscribed_noise_sigmas``: the mean bounds are widened, and the spread bound grows, by
      this many standard deviations of the angle noise that ``range_std_m`` causes at each
      point (``range_std * sqrt(1/|PA|^2 + 1/|PB|^2)``): on a 4-beam cluster 2.5 m away that is
      15 degrees, on a 20-beam cluster at 0.5 m 2 degrees.
    - ``inscribed_min_chord_m``: clusters with a shorter chord skip the inscribed-angle test.
    - ``inscribed_end_fraction``: interior points within this fraction of the chord from either
      end are left out of the inscribed-angle statistics.
    - ``min_radius_m`` / ``max_radius_m``: accepted radius (of the radius used, and of the free
      Hyper fit where that is informative: see ``free_radius_min_points``).
    - ``free_radius_min_points``: the free fit's radius is checked (bounds and agreement) only on
      clusters of at least this many points and a chord of ``inscribed_min_chord_m``; on fewer
      points at 1 cm noise it is noise (4 points of a 9 cm cylinder at 2.5 m: anything from a
      line to 3 cm).
    - ``radius_agreement``: there, the free radius may differ from the radius used by at most
      this fraction of it (rejects pieces of larger curves).
    - ``known_radius_m``: radius of the landmarks when they are all alike (nusim's 38 mm
      obstacles, for example): the centre then comes from the fixed-radius fit and the
      cluster's bearing span must match ``2 asin(R / D)``.  ``None`` (default): unknown or
      mixed sizes.
    - ``radius_from_beam_width``: with ``known_radius_m`` unset, take the radius from the
      angle the cluster subtends, ``R = D sin(W / 2)`` with ``W`` the bearing span of its beams
      plus one increment and ``D`` the centre distance, alternating with the fixed-radius
      centre fit (default).  The edge beams of a cylinder graze it, so ``W`` is known to about
      one beam whatever the range noise, while the curvature of 4-10 points with 1 cm noise
      barely constrains ``R``: on the simulated ``landmark_field`` this halves the centre error
      of the free Hyper fit (``False``: centre and radius of the Hyper fit).
    - ``max_fit_rmse_m``: largest RMS distance of the points from the final circle (three
      times the lidar's range noise).
    - ``min_visible_fraction`` / ``max_extra_beams`` (with ``known_radius_m``): the cluster's
      bearing span must be at least this fraction of ``2 asin(R / D)`` less one beam, and at
      most that plus this many beam increments (a piece of wall can span more).
    - ``occlusion_margin_m``: a cluster whose neighbouring beam (just beyond either end)
      returns from something at least this much nearer is occluded: a partial arc, dropped.
    - ``range_std_m``: standard deviation of one beam's range [m] (LDS-01: 1 cm) and
      ``beam_angle_std_rad``: of its direction, the inputs of the centre covariance model.
    - ``center_std_floor_m``: isotropic standard deviation added to every centre [m] for what
      the first-order point-noise model leaves out (its nonlinearity on clusters of 4-6 points,
      a landmark not perfectly round).
    - ``radius_prior_fit``: with the width radius, fit centre and radius of the clusters of
      ``min_points`` beams together to the points, the width radius as a prior (step 4 of
      :mod:`twinslam.frontend.cylinders`): their range errors are then less shared by
      successive sightings, which a consistency study needs, while on few, noisy points the
      centre itself can be worse.
      ``False`` (default): the width radius alone, as on every other cluster.
    """

    min_range_m: float = 0.12
    max_range_m: float = 3.5
    cluster_gap_m: float = 0.15
    max_missing_beams: int = 1
    min_points: int = 4
    chord_slack_m: float = 0.04
    inscribed_angle_min_rad: float = math.radians(80.0)
    inscribed_angle_max_rad: float = math.radians(140.0)
    inscribed_angle_std_max_rad: float = math.radians(15.0)
    inscribed_noise_sigmas: float = 2.0
    inscribed_min_chord_m: float = 0.1
    inscribed_end_fraction: float = 0.2
    min_radius_m: float = 0.03
    max_radius_m: float = 0.25
    free_radius_min_points: int = 8
    radius_agreement: float = 1.0
    known_radius_m: float | None = None
    radius_from_beam_width: bool = True
    max_fit_rmse_m: float = 0.03
    min_visible_fraction: float = 0.6
    max_extra_beams: float = 1.5
    occlusion_margin_m: float = 0.05
    range_std_m: float = 0.01
    beam_angle_std_rad: float = 0.001
    center_std_floor_m: float = 0.003
    radius_prior_fit: bool = False

    def __post_init__(self) -> None:
        for f in fields(self):
            value = getattr(self, f.name)
            if (value is None and f.name == "known_radius_m") or f.name in (
                "radius_from_beam_width",
                "radius_prior_fit",
            ):
                continue
            require_nonnegative("DetectorConfig", **{f.name: value})
        if not isinstance(self.max_missing_beams, int):
            raise ConfigError("DetectorConfig.max_missing_beams must be an integer")
        if not isinstance(self.min_points, int) or self.min_points < 3:
            raise ConfigError(
                f"DetectorConfig.min_points must be an integer >= 3 (a circle has three "
                f"parameters), got {self.min_points!r}"
            )
        pairs = (
            ("min_range_m", "max_range_m"),
            ("inscribed_angle_min_rad", "inscribed_angle_max_rad"),
            ("min_radius_m", "max_radius_m"),
        )
        for lo, hi in pairs:
            if getattr(self, lo) >= getattr(self, hi):
                raise ConfigError(f"DetectorConfig.{lo} must be below DetectorConfig.{hi}")
        for name in ("cluster_gap_m", "range_std_m"):
            if getattr(self, name) <= 0:
                raise ConfigError(f"DetectorConfig.{name} must be positive")
        if self.known_radius_m is not None and self.known_radius_m <= 0:
            raise ConfigError("DetectorConfig.known_radius_m must be positive (or None)")
        if self.inscribed_end_fraction >= 0.5:
            raise ConfigError("DetectorConfig.inscribed_end_fraction must be below 0.5")
        if self.inscribed_angle_max_rad > math.pi:
            raise ConfigError("DetectorConfig.inscribed_angle_max_rad must be at most pi")

    @property
    def max_chord_m(self) -> float:
        """Widest cluster (end to end) that may be a cylinder [m]."""
        r = self.known_radius_m if self.known_radius_m is not None else self.max_radius_m
        return 2.0 * r + self.chord_slack_m
