"""The vision estimator: camera frames and attitude in, the law's measurements out (pure; no I/O).

Parts: ``attitude`` (attitude at a frame's time from a telemetry history), ``tracker`` (pyramidal Lucas–Kanade
on Shi–Tomasi corners), ``ground`` (w = v/h from the flat-ground flow model), ``target`` (the landing pad's
bearing, from any visible subset of its markers), ``pad_layout`` (the pad layout files of configs/pads/),
``obstacles`` (tracks that do not fit the ground, clustered, with ḋ/d from their flow), and ``estimator``
(the per-frame pipeline and its failure policy).
"""
