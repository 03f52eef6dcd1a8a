"""Cortex-M target: the float step cross-compiled for Cortex-M4F / M7 and run under QEMU."""
