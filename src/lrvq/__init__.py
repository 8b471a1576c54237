"""lrvq: trajectory forecasting with low-rank adapted VQ-VAE codebooks (LRVQ, ICPR 2024)."""

__version__ = "0.1.0"
