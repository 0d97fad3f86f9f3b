"""The lab: tools that measured and diagnosed the pipeline, beside the paper's core.

`bench` (`make bench`: throughput of every stage), `probe` (does a critic learn from
uniform grasps?), `diagnose` (what a trained run's critic and actor do), `compare` (two runs
paired episode by episode). The core (`wce_mjx.*` outside `lab`) never imports from here.
"""
