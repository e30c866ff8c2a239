"""The vehicle model: parameters (:mod:`.params`), tires (:mod:`.tires`), the
single-track dynamics (:mod:`.dynamics`), published presets (:mod:`.presets`,
``python -m bicycle_env.vehicle``), friction profiles (:mod:`.friction`), vehicle
distributions (:mod:`.distributions`) and actuators and sensor noise
(:mod:`.actuators`). Imports only :mod:`bicycle_env.common`.
"""
