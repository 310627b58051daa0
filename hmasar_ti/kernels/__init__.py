"""Taichi kernels of the HMA-SAR world, one concern per module; pure functions of the ndarrays handed to them."""
