"""Pure physics kernels: arrays in, arrays out, no ASE objects."""
