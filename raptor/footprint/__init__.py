"""The laptop-side planner: camera mounting ("functional footprint") optimisation and zig-zag plans.

``paper_model`` reproduces the paper's closed form; the coverage modules (``camera``,
``coverage_*``, ``sweep``, ``true_model``) measure what the camera really sees; ``optimise``
runs pymoo; ``zigzag_paper`` turns a design into plan motions; ``service.plan_request`` is the
one planning entry point used by ``raptor plan`` and the Zenoh planner service.
"""
