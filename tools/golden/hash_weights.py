"""Deterministic weights that the Rust tests can regenerate bit for bit (sp_testing::hash_weights):
u = top 24 bits of splitmix64(fnv1a(name) ^ i) mapped to [-1, 1), scaled in float64, stored as
float32. Used where a fixture would otherwise have to carry millions of weights."""
import numpy as np

MASK = (1 << 64) - 1


def fnv1a(name: str) -> int:
    h = 0xCBF29CE484222325
    for b in name.encode():
        h = ((h ^ b) * 0x100000001B3) & MASK
    return h


def uniform(name: str, n: int) -> np.ndarray:
    with np.errstate(over="ignore"):
        z = np.uint64(fnv1a(name)) ^ np.arange(n, dtype=np.uint64)
        z = z + np.uint64(0x9E3779B97F4A7C15)
        z = (z ^ (z >> np.uint64(30))) * np.uint64(0xBF58476D1CE4E5B9)
        z = (z ^ (z >> np.uint64(27))) * np.uint64(0x94D049BB133111EB)
        z = z ^ (z >> np.uint64(31))
    return (z >> np.uint64(40)).astype(np.float64) / float(1 << 24) * 2.0 - 1.0


def value(name: str, shape) -> np.ndarray:
    """1-D `*weight` (norm gammas) and `*running_var`: 1 + 0.2u; other 0-D and 1-D (biases, betas): 0.1u;
    2-D and up (conv, linear): u / sqrt(fan_in), fan_in = numel / shape[0]."""
    n = int(np.prod(shape))
    u = uniform(name, n)
    if len(shape) <= 1:
        v = 1.0 + 0.2 * u if name.endswith(("weight", "running_var")) else 0.1 * u
    else:
        v = u * np.sqrt(1.0 / (n // shape[0]))
    return v.astype(np.float32).reshape(shape)
