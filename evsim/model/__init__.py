"""The vehicle as parameters: frozen dataclasses of SI values (chassis, tyres, gearbox,
motor and its map or loss model, battery, regenerative braking, environment).

Built by the readers (:mod:`evsim.inputs.vehicle`), taken by the engines.
Imports: :mod:`evsim.physics` and the foundation (constants, errors) only.
"""
