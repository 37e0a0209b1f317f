"""The application layer of ``mca-fem run``: a scene wired into solvers per mode, one simulate
loop over a small stepper interface, the records and outputs of a run, the output-folder policy.

* :mod:`~mca_fem.runner.folder` -- the output folder (what may be replaced) and ``scene.toml``;
* :mod:`~mca_fem.runner.control` -- clean stops (Ctrl-C, ``stop_after_steps``) and the restart
  entry of ``summary.json``;
* :mod:`~mca_fem.runner.automata_setup` -- mode ``mca``'s automata and the conditions on them
  (also used by the coupled wiring, :mod:`mca_fem.coupled_run`);
* :mod:`~mca_fem.runner.fem_setup` -- mode ``fem``'s continuum and its conditions;
* :mod:`~mca_fem.runner.records` -- load logs and the figures of a run;
* :mod:`~mca_fem.runner.steppers` -- one stepper per mode, all with the same interface;
* :mod:`~mca_fem.runner.loop` -- the simulate loop shared by the three modes;
* :mod:`~mca_fem.runner.report` -- ``summary.json`` and the pictures of each mode.
"""
