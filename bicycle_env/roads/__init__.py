"""Roads: the :class:`Road` model (:mod:`.road`), the readers of outside formats
(:mod:`.readers`: OpenDRIVE maps, racetrack-database circuits), the speed profile
(:mod:`.speed_profile`) and drawing (:mod:`.drawing`, ``python -m bicycle_env.roads``)."""

from . import readers  # noqa: F401  (registers the road formats)
from .road import ROAD_FORMATS, Road, RoadFormat, register_road_format

__all__ = ["ROAD_FORMATS", "Road", "RoadFormat", "register_road_format"]
