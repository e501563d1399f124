"""Whole-bench pipelines that chain signals, models and estimators on one recording.

* :mod:`vsensor.pipeline.torque` — T_CAD against the rigid-body and dynamic-crankshaft
  models (§4.4, §5.1–5.2);
* :mod:`vsensor.pipeline.bench` — the pressure estimate of every cylinder of a bench file by
  any registered estimator (:mod:`vsensor.estimators.registry`; the chain behind
  ``vsensor estimate``);
* :mod:`vsensor.pipeline.batch` — per-cycle estimates of a bench file and estimates over many
  recordings (``vsensor estimate DIR``, ``vsensor batch``), with the same defaults as one file;
* :mod:`vsensor.pipeline.streaming` — per-cycle estimates from edge times as they arrive;
* :mod:`vsensor.pipeline.calibrate` — calibrate once on a few instrumented working points
  (the production wheel's teeth and the mechanics; ``vsensor calibrate``), then run crank only.
"""
