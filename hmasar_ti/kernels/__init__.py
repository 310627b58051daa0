"""Taichi kernels of the HMA-SAR world, one concern per module; pure functions of the ndarrays handed to them.

An augmented assignment to an ndarray element (`x[i] += v`, `x[i] |= v`) compiles to an atomic in
Taichi. Where one thread owns the element the kernels write `x[i] = x[i] + v` instead: the same
result, and it runs on every backend (bitwise and 64-bit atomics are not portable to every GPU
backend; an atomic OR on an ndarray voids the whole shader on Vulkan)."""
