"""The training harness every trainer runs through (docs/training.md).

- :mod:`~adr1.train.settings` — :class:`TrainSettings`, the optimisation settings (apart from model configs).
- :mod:`~adr1.train.schedule` — the learning rate of a step (constant, linear warm-up, warm-up + cosine).
- :mod:`~adr1.train.batches` — epoch-ordered batches and draws with replacement.
- :mod:`~adr1.train.run` — resume-or-refuse: fingerprints compared field by field.
- :mod:`~adr1.train.checkpoint` — the one checkpoint format (``config.json`` commit point, step-named safetensors).
- :mod:`~adr1.train.metrics` — ``metrics.jsonl``; :mod:`~adr1.train.curves` — its PNG of panels.
- :mod:`~adr1.train.distributed` — the DDP context (torchrun; gloo on CPUs, NCCL on GPUs).
- :mod:`~adr1.train.loop` — :class:`~adr1.train.loop.Trainer` and :func:`~adr1.train.loop.fit`.

The submodules that need torch are imported by name (``from adr1.train.loop import fit``), so
``import adr1.train`` stays light.
"""
