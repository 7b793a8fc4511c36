"""Generic motion geometry shared by the procedural world and the planners.

:mod:`~adr1.motion.paths` (arc-length polylines: :class:`~adr1.motion.paths.Path`),
:mod:`~adr1.motion.idm` (the Intelligent Driver Model) and :mod:`~adr1.motion.blend` (the
quintic smoothstep).
"""
