"""The environments: the task's validated spec (:mod:`.spec`), the single env
(:mod:`.single_env`), the native vector env (:mod:`.vector_env`), the SB3 adapter
(:mod:`.sb3`), rendering (:mod:`.rendering`) and the id registration
(:mod:`.registration`). Imports the floors below (core, roads, vehicle, common).
"""
