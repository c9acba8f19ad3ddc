"""Pure numerics of the bench: parameters, drive chain, stick-slip plant, sensor. No clock, no I/O."""
