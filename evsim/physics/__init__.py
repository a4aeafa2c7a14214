"""Pure physics: numpy functions of arrays, SI units, no I/O, no state."""
