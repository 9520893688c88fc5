"""The paper's comparative experiments as closed-loop simulator runs (Sec. VI of the paper).

Each experiment is a handful of :class:`RunSpec` — one ``simulate_closed_loop`` each, fully
described by its :class:`~lapkit.sim.loop.SimSettings` and true-friction profile — placed on
lapkit's track by :mod:`lapkit.reproduce.zones`. The choices (controller, start, length,
friction) and why are in docs/reproduce.md; the runs are independent and seeded.
"""

from __future__ import annotations

import enum
import hashlib
import json
from dataclasses import asdict, dataclass, field, replace

from lapkit.reproduce.zones import (
    PAPER_TURN3_SPEEDS_MPS,
    PAPER_TURN7_SPEEDS_MPS,
    BrakingZone,
    braking_zones,
    closest_zone,
)
from lapkit.sim.loop import SimSettings


class ExperimentId(enum.Enum):
    """The paper's experiments (docs/reproduce.md)."""

    E1 = "E1"  #: dynamic brake balance against static ratios 1 / 3 / 5 (Sec. VI-A)
    E2 = "E2"  #: the brake-split yaw moment τ_bb modelled or not (Sec. VI-B)
    E3 = "E3"  #: adaptive against fixed friction from μ 0.85, μ_lim 0.9 (Sec. VI-C)
    E4 = "E4"  #: adaptive against fixed on a friction drop at the hairpin (Sec. VI-C)
    E5 = "E5"  #: the UKF from three initial guesses, two runs each (Sec. VI-C)
    E6 = "E6"  #: solve time and iterations of the paper's configuration (Sec. VI)

    @classmethod
    def parse(cls, text: str) -> list[ExperimentId]:
        """``all`` or a comma list such as ``E1,E3`` → the experiments, in order."""
        from lapkit.errors import InputError

        if text.strip().lower() == "all":
            return list(cls)
        out = []
        for part in (p.strip().upper() for p in text.split(",") if p.strip()):
            try:
                out.append(cls(part))
            except ValueError:
                known = ", ".join(e.value for e in cls)
                raise InputError(f"unknown experiment {part!r} (known: {known}, all)",
                                 source="experiments") from None
        if not out:
            raise InputError("no experiment given (E1…E6 or all)", source="experiments")
        return sorted(set(out), key=list(cls).index)


TITLES = {
    ExperimentId.E1: "Dynamic brake balance against static ratios",
    ExperimentId.E2: "The brake-split yaw moment τ_bb",
    ExperimentId.E3: "Adaptive against fixed friction, conservative start",
    ExperimentId.E4: "Adaptive against fixed friction on a friction drop",
    ExperimentId.E5: "UKF convergence from three initial guesses",
    ExperimentId.E6: "Solve time and iterations",
}


@dataclass(frozen=True)
class FrictionSpec:
    """The plant's true friction: its nominal μ, or ``factor`` × it on ``[start, end]`` m
    (``lapkit.sim.friction.drop``, 20 m ramps)."""

    factor: float = 1.0
    start_m: float = 0.0
    end_m: float = 0.0

    def profile(self, plant_vehicle, length_m: float):
        from lapkit.sim.friction import constant, drop

        t = plant_vehicle.tyres
        if self.factor == 1.0:
            return constant(t.mu_front, t.mu_rear, "nominal")
        return drop(length_m, t.mu_front, t.mu_rear, factor=self.factor,
                    start_m=self.start_m, end_m=self.end_m)


@dataclass(frozen=True)
class RunSpec:
    """One closed-loop run of an experiment."""

    key: str  #: unique file stem, e.g. ``E1-static-3``
    experiment: ExperimentId
    label: str  #: the legend's name
    settings: SimSettings
    friction: FrictionSpec = field(default_factory=FrictionSpec)
    track: str = "thunderhill_west"
    vehicle: str = "lc500"

    def digest(self) -> str:
        """A hash of everything that decides the run's result — its settings, the NMPC's
        and the plant's defaults, lapkit's version (a stored run with another digest is
        stale and rerun)."""
        from lapkit import __version__
        from lapkit.nmpc import NmpcSettings
        from lapkit.sim.plant import PlantSettings

        text = json.dumps({"settings": self.settings.to_dict(), "friction": asdict(self.friction),
                           "track": self.track, "vehicle": self.vehicle,
                           "nmpc": asdict(NmpcSettings()), "plant": asdict(PlantSettings()),
                           "version": __version__}, sort_keys=True, default=str)
        return hashlib.sha256(text.encode()).hexdigest()[:16]


@dataclass(frozen=True)
class Placement:
    """Where the experiments run on the track (from the reference lap)."""

    turn3: BrakingZone  #: the paper's turn 3 (E1, E2)
    turn7: BrakingZone  #: the paper's turn 7 (E4)
    length_m: float

    @classmethod
    def of(cls, reference, track) -> Placement:
        zones = braking_zones(reference, track)
        return cls(turn3=closest_zone(zones, PAPER_TURN3_SPEEDS_MPS, heavy=True),
                   turn7=closest_zone(zones, PAPER_TURN7_SPEEDS_MPS),
                   length_m=track.length_m)


#: E1's static brake ratios τ_f/τ_r and its runs (keys ``E1-<name>``), the dynamic first
E1_STATIC_RATIOS = (1.0, 3.0, 5.0)
E1_RUNS = ("dynamic", *(f"static-{r:g}" for r in E1_STATIC_RATIOS))
#: the run up to a zone (m before the reference's speed maximum) and the run out after its apex
ZONE_LEAD_M, ZONE_TAIL_M = 200.0, 150.0
#: E4: how far before the hairpin's braking the run starts and the friction drop begins, m
E4_LEAD_M, E4_DROP_LEAD_M = 700.0, 500.0
#: E4: the true friction over the drop, × the plant's nominal (the paper gives no profile;
#: docs/reproduce.md): its Fig. 8's 0.93, and a stronger drop that exceeds μ_lim's 5 % margin
#: by more; and where the drop ends after the apex, m
E4_DROP_FACTORS, E4_DROP_TAIL_M = (0.93, 0.85), 150.0
#: the paper's initial friction guesses (Sec. VI-C)
PAPER_MU_NOMINAL = (1.003, 1.04)
E5_STARTS = {"low": (0.7, 0.7), "medium": (0.85, 0.85), "nominal": PAPER_MU_NOMINAL}


def e4_tag(factor: float) -> str:
    """The key suffix of E4's runs at a drop ``factor`` (none for the first, 0.93)."""
    return "" if factor == E4_DROP_FACTORS[0] else f"-{factor:g}"


def _zone_window(zone: BrakingZone, quick: bool) -> tuple[float, float]:
    """(s0, distance) covering ``zone`` with its run up and run out (shorter when quick)."""
    lead, tail = (ZONE_LEAD_M / 2, ZONE_TAIL_M / 3) if quick else (ZONE_LEAD_M, ZONE_TAIL_M)
    s0 = zone.entry_m - lead
    end = zone.apex_m + tail
    return s0, end - s0


def experiment_runs(experiment: ExperimentId, place: Placement, base: SimSettings, *,
                    quick: bool = False) -> list[RunSpec]:
    """The runs of ``experiment``; ``base`` carries the common settings (solver, rates)."""
    E = ExperimentId
    if experiment is E.E1:
        s0, dist = _zone_window(place.turn3, quick)
        # fixed, known friction: the comparison is of brake balance, not of estimation
        common = replace(base, s0_m=s0, distance_m=dist, mu_limit=0.9, controller="fixed")
        runs = [RunSpec("E1-dynamic", experiment, "dynamic balance", common)]
        runs += [RunSpec(f"E1-static-{r:g}", experiment, f"static {r:g}",
                         replace(common, static_brake_ratio=float(r), load_transfer=False))
                 for r in E1_STATIC_RATIOS]
        return runs
    if experiment is E.E2:
        s0, dist = _zone_window(place.turn3, quick)
        common = replace(base, s0_m=s0, distance_m=dist, controller="fixed")
        return [RunSpec("E2-tau-bb", experiment, "τ_bb modelled", common),
                RunSpec("E2-no-tau-bb", experiment, "τ_bb not modelled",
                        replace(common, tau_bb=False))]
    if experiment is E.E3:
        dist = 0.3 * place.length_m if quick else place.length_m
        common = replace(base, s0_m=0.0, distance_m=dist, mu_limit=0.9, mu_init=0.85)
        return [RunSpec("E3-adaptive", experiment, "adaptive", common),
                RunSpec("E3-fixed", experiment, "fixed", replace(common, controller="fixed"))]
    if experiment is E.E4:
        z = place.turn7
        lead = E4_LEAD_M / 3 if quick else E4_LEAD_M
        s0 = z.entry_m - lead
        end = z.apex_m + E4_DROP_TAIL_M
        drop_start = z.entry_m - min(E4_DROP_LEAD_M, lead - 50.0)
        common = replace(base, s0_m=s0, distance_m=end - s0, mu_limit=0.95,
                         mu_init_front=1.004, mu_init_rear=1.03)
        runs = []
        for factor in E4_DROP_FACTORS:
            friction = FrictionSpec(factor, drop_start % place.length_m, end % place.length_m)
            tag = e4_tag(factor)
            runs += [RunSpec(f"E4-adaptive{tag}", experiment, f"adaptive, drop {factor:g}",
                             common, friction),
                     RunSpec(f"E4-fixed{tag}", experiment, f"fixed, drop {factor:g}",
                             replace(common, controller="fixed"), friction)]
        return runs
    if experiment is E.E5:
        dist = 0.3 * place.length_m if quick else 2.0 * place.length_m
        runs = []
        for name, (mf, mr) in E5_STARTS.items():
            for seed in (1, 2):
                runs.append(RunSpec(f"E5-{name}-{seed}", experiment,
                                    f"{name} ({mf:g}/{mr:g}), run {seed}",
                                    replace(base, s0_m=0.0, distance_m=dist, seed=seed,
                                            mu_init_front=mf, mu_init_rear=mr)))
        return runs
    return []  # E6 is not a simulator run (lapkit.reproduce.solve_times)
