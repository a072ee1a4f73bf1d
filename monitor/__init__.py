"""Condition monitoring of steel-cord rubber conveyor belts.

The physics (PHYSICS.md): Kelvin cords in parallel with a standard-linear-solid rubber matrix,
identified window by window from a first-order Fourier fit of force and displacement.

Modules, from the physics outwards:

- :mod:`monitor.physics.model` - belt geometry, cords, rubber, steady-state coefficients;
- :mod:`monitor.physics.simulate` - exact time-domain simulation for any displacement history;
- :mod:`monitor.physics.fourier` - batched Fourier fits with covariance, frequency estimation;
- :mod:`monitor.physics.inversion` - coefficients to moduli and damping, with covariance;
- :mod:`monitor.physics.joint` - joint identification across frequencies;
- :mod:`monitor.physics.laws`, :mod:`monitor.physics.paper` - the paper's M/f/T laws and tables.
"""
__version__ = "0.1.0"
