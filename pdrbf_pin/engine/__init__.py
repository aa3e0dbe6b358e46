"""The simulation engine's rooms (:func:`pdrbf_pin.simulation.simulate` is the entry):
``settings`` (timing, actuators, the defaults), ``disturbances``, ``stiffness`` (the automatic
plant step), ``run`` (the stages' shared state), ``compiled`` (the whole loop in numba) with
``native_calls`` (its calls into the extension) and ``numba_cache`` (its cache kept in step with
the sources it inlines), ``python_loop`` (for laws written in Python) and ``results``."""
