"""Warp kernels of warp_sro (installed as ``warp_sro.kernels``).

Kernels only: no launches, no NumPy, no torch. The public functions in ``warp_sro`` launch them.
"""
