"""Device simulators shipped to users: physics apart from I/O.

Physics, no I/O, time as an argument: ``motor.py`` (DC motor, friction, heat, profile),
``plant.py`` (what the motor turns: the crank-plant protocol and the built-in load),
``servo.py`` (one X-series servo's firmware behaviour). I/O shells: ``dxl_bus.py`` +
``dxl_server.py`` (Protocol 2.0 on a pty), ``stepper_sim.py`` (our firmware under simavr).
"""
