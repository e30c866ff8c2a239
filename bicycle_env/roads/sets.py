"""Named sets of roads: the shipped real roads, generated roads, and the mix the
roads task (``BicycleRoads-v0``) trains on.

The shipped circuits (``bicycle_env/data/tracks``, from the TUMFTM racetrack
database, LGPL-3.0) are split in two: :data:`TRAINING_CIRCUITS`, which the roads
task's road set holds, and :data:`HELD_OUT_CIRCUITS`, which no road set here holds,
so that an agent can be judged on circuits it never saw. The OpenDRIVE lanes
(``bicycle_env/data/opendrive``) are all in the training set.

Reading a circuit fits a spline through its survey points (scipy, the ``maps``
extra); each road is read once per process and then shared (Roads are immutable).
"""

from __future__ import annotations

import functools
from pathlib import Path

import numpy as np

from ..vehicle.params import GRAVITY
from .road import Road

DATA = Path(__file__).resolve().parents[1] / "data"
#: The OpenDRIVE lanes shipped: (file, road id, lane id), each a Road from that lane's start.
OPENDRIVE_LANES = (("curves.xodr", "1", -1), ("e6mini.xodr", "0", -2), ("circle_300m.xodr", "1", -1))
#: Circuits the roads task trains on (file stems in data/tracks).
TRAINING_CIRCUITS = ("Monza", "Spa", "Norisring", "Suzuka", "Austin", "Budapest", "Melbourne", "Sakhir",
                     "Shanghai", "Spielberg", "Sepang", "Montreal")
#: Circuits kept out of every training set here: an agent's score on them is its score
#: on circuits it never saw.
HELD_OUT_CIRCUITS = ("Silverstone", "Zandvoort", "Catalunya", "Hockenheim", "BrandsHatch", "Nuerburgring")
#: The roads task's generated roads: how many, their length [m] and design speed [m/s]
#: and lateral acceleration [m/s^2] (the generated roads of the v0 ids), and the seed
#: of the first (seeds count up from it, clear of the held-out evaluation seeds
#: 10000-10019, which are episode seeds of the v0 ids' random roads, not these).
GENERATED_ROADS = 12
GENERATED_LENGTH = 2500.0
GENERATED_DESIGN_SPEED = 20.0
GENERATED_LATERAL_ACCELERATION = 0.3 * GRAVITY
GENERATED_SEED = 50_000


@functools.lru_cache(maxsize=None)
def circuit(name: str) -> Road:
    """The shipped circuit ``name`` (a file stem of data/tracks, e.g. ``"Monza"``)."""
    path = DATA / "tracks" / f"{name}.csv"
    if not path.is_file():
        known = sorted(p.stem for p in (DATA / "tracks").glob("*.csv"))
        raise ValueError(f"no shipped circuit {name!r}; the circuits are {known}")
    return Road.from_track_csv(path)


@functools.lru_cache(maxsize=None)
def opendrive_lane(file: str, road_id: str, lane_id: int) -> Road:
    """The centre of lane ``lane_id`` of the shipped OpenDRIVE map ``file``, from road ``road_id``."""
    return Road.from_opendrive(DATA / "opendrive" / file, road_id, lane_id)


def opendrive_lanes() -> tuple[Road, ...]:
    """The shipped OpenDRIVE lanes (:data:`OPENDRIVE_LANES`)."""
    return tuple(opendrive_lane(*lane) for lane in OPENDRIVE_LANES)


def circuits(names) -> tuple[Road, ...]:
    """The shipped circuits of ``names``."""
    return tuple(circuit(name) for name in names)


@functools.lru_cache(maxsize=None)
def generated_roads(count: int = GENERATED_ROADS, seed: int = GENERATED_SEED) -> tuple[Road, ...]:
    """``count`` generated roads (:meth:`Road.random`), road k from seed ``seed + k``."""
    return tuple(Road.random(np.random.default_rng(seed + k), length=GENERATED_LENGTH,
                             design_speed=GENERATED_DESIGN_SPEED,
                             max_lateral_acceleration=GENERATED_LATERAL_ACCELERATION)
                 for k in range(count))


def training_roads() -> tuple[Road, ...]:
    """The roads task's road set: the generated roads, then the OpenDRIVE lanes, then
    the training circuits; each reset draws one uniformly."""
    return generated_roads() + opendrive_lanes() + circuits(TRAINING_CIRCUITS)


def held_out_circuits() -> tuple[Road, ...]:
    """The circuits no road set here holds (:data:`HELD_OUT_CIRCUITS`)."""
    return circuits(HELD_OUT_CIRCUITS)
