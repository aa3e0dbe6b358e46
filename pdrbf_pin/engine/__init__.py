"""The simulation engine's compiled parts: the whole closed loop in one call
(:mod:`~pdrbf_pin.engine.compiled`) and its calls into the extension
(:mod:`~pdrbf_pin.engine.native_calls`). :func:`pdrbf_pin.simulation.simulate` is the entry."""
