"""Occ3D-nuScenes as a data source beside the procedural world.

:mod:`~adr1.occ3d.layout` (``annotations.json`` and the ``gts/`` folder layout),
:mod:`~adr1.occ3d.frame` (one ``labels.npz`` frame), :mod:`~adr1.occ3d.reader` (``adr1
import-occ3d``: scenes into clips in their anchor frames), :mod:`~adr1.occ3d.nuscenes_instances`
(agents from nuScenes annotations, the optional ``nuscenes`` extra), :mod:`~adr1.occ3d.writer`
(``adr1 export-occ3d``) and :mod:`~adr1.occ3d.cli`.
"""
