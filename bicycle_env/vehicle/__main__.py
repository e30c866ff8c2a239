"""``python -m bicycle_env.vehicle``: the vehicle presets and their handling numbers."""

from .presets import main

main()
