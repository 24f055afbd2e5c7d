"""Benchmark metrics as torchmetrics: LaFAN1 in-betweening (L2Q, L2P, NPSS), TEMOS text-to-motion
(APE, AVE, best of k), foot skating, and the dance Beat Alignment Score and Physical Foot Contact. Every state is sum-reducible,
so DDP sync is exact."""

from mofusion.metrics.dance import BeatAlignmentScore, PhysicalFootContact
from mofusion.metrics.inbetween import L2P, L2Q, NPSS
from mofusion.metrics.skating import FootSkating
from mofusion.metrics.text import APE, AVE, BestOfK, temos_transform

__all__ = ["APE", "AVE", "BeatAlignmentScore", "BestOfK", "FootSkating", "L2P", "L2Q", "NPSS", "PhysicalFootContact", "temos_transform"]
