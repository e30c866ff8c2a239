"""``python -m bicycle_env.roads PATH --out FIG.png``: draw a road file."""

from .drawing import main

main()
