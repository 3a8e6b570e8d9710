"""Perception: depth frame → fingertip target.

The engine calls :func:`make_pipeline` once and :meth:`Pipeline.process` per frame. The filters themselves
(PCL-exact VoxelGrid, StatisticalOutlierRemoval, RadiusOutlierRemoval, the depth crop) live in their own modules
and work on plain ``(N, 3)`` float32 clouds.
"""

from follow.perception.pipeline import Detection, Pipeline, Timer, make_pipeline

__all__ = ["Detection", "Pipeline", "Timer", "make_pipeline"]
