"""Helpers every floor may use: named flat layouts (:mod:`.layout`), compiled
trigonometry (:mod:`.trig`), the counter-based episode RNG (:mod:`.episode_rng`),
the command lines' argument types (:mod:`.cli`) and the cold-compile notice
(:mod:`.compile_notice`). Imports nothing else of the package.
"""
