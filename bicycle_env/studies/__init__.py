"""Studies on top of the envs: scenarios (:mod:`.scenario`, the catalogue
:mod:`.catalogue`, the runner :mod:`.runner`, open- and closed-loop drivers
:mod:`.driver`), handling metrics (:mod:`.metrics`), replay wrappers
(:mod:`.wrappers`), SB3 metric callbacks (:mod:`.callbacks`) and the report
(:mod:`.report`, ``python -m bicycle_env.studies.report``). Imports every floor below.
"""
