"""Templates of the generated files, one folder per backend."""
