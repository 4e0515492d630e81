"""Foundations every layer uses, with NumPy and the standard library only: files (atomic writes, data files), quat (quaternions), rng (hashed randomness)."""
