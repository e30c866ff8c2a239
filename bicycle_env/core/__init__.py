"""The compiled core: the flat layouts the kernels read (:mod:`.layouts`), the block
buffer and vehicle block kernels (:mod:`.block`), the road tables and road kernels
(:mod:`.road_kernels`) and the lane-keeping task's kernels (:mod:`.lane_keeping`).
Imports the vehicle, roads and common floors.
"""
