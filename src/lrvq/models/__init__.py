"""Networks of LRVQ: social-temporal blocks, codebooks and the stage-1 VQ-VAE."""

from .blocks import (
    AgentLayout,
    CrossAttentionBlock,
    MultiHeadAttention,
    SocialTemporalBlock,
    TemporalEncoding,
    as_layout,
    sinusoidal_encoding,
)
from .codebooks import (
    Codebook,
    FullRankCodebook,
    LowRankCodebook,
    StaticCodebook,
    build_codebook,
    codebook_usage,
    lambda_xi,
    lambda_xi_schedule,
    lookup,
    quantize,
)
from .vqvae import VQVAE, trajectory_features

__all__ = [
    "AgentLayout",
    "CrossAttentionBlock",
    "MultiHeadAttention",
    "SocialTemporalBlock",
    "TemporalEncoding",
    "as_layout",
    "sinusoidal_encoding",
    "Codebook",
    "FullRankCodebook",
    "LowRankCodebook",
    "StaticCodebook",
    "build_codebook",
    "codebook_usage",
    "lambda_xi",
    "lambda_xi_schedule",
    "lookup",
    "quantize",
    "VQVAE",
    "trajectory_features",
]
