"""
The paper study: the paper's parametric study (sections 3 and 4) rerun as offline sweeps.

With a verdict on every written claim. Pure Python over the model and the sweep layer (no ROS).

``cases`` (what is swept) -> ``study`` (running the cases, reading the CSVs back) -> ``measures``
(numbers per case) -> ``claims`` (verdicts) -> ``figures`` and ``report`` (the outputs). The
command line is :mod:`gear_rig_sim.cli.paper_study`.
"""
