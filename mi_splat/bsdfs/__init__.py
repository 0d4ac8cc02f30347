"""BSDF plugins registered by ``import mi_splat``."""
