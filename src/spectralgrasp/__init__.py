"""SpectralGrasp."""
