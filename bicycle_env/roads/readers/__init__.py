"""Readers of road data from outside: each module reads one format into a
:class:`~bicycle_env.roads.road.Road` and registers it in
:data:`~bicycle_env.roads.road.ROAD_FORMATS`. A new format is a module here and
its import below."""

from . import opendrive, tracks  # noqa: F401  (each registers its formats)
