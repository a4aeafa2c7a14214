"""Braking: how a braking demand splits between recuperation and the friction brakes.

When the wheel power is negative the vehicle must shed energy. A share of it
is offered to the motor (:func:`recuperation_share`), faded out at low speed,
where real drives hand over to the friction brakes; the motor takes at most
its recuperation limits (:func:`recuperation_power_cap_w`, on the motor side
of the gearbox); everything it does not take is friction braking, dissipated.

Scalar equations in SI units (:mod:`evsim.physics.equation`). The paper's own
model recuperates through the same map as it motors (Section III) and states
no limits; the share, the fade and the caps are evsim's, neutral by default
(share 1, no fade, no cap).
"""

from __future__ import annotations

import math

from evsim.physics.equation import equation


@equation
def recuperation_share(fraction: float, fade_speed_kmh: float, speed_mps: float) -> float:
    r"""Share of the braking power offered to the motor [-].

    .. math:: s = f \cdot \mathrm{clip}\left(\frac{v}{v_{fade}}, 0, 1\right)\ (v_{fade} > 0),
              \qquad s = f\ (v_{fade} = 0)

    Parameters
    ----------
    fraction : f, the share at speed [-] (1 = all braking power to the motor)
    fade_speed_kmh : v_fade, below which the share falls linearly to 0 [km/h]; 0 = no fade
    speed_mps : the step's mean speed v [m/s]
    """
    share = fraction
    if fade_speed_kmh > 0:
        share = share * min(max(speed_mps / (fade_speed_kmh / 3.6), 0.0), 1.0)
    return share


@equation
def recuperation_power_cap_w(
    max_power_w: float,
    max_torque_nm: float,
    envelope_torque_nm: float,
    limit_to_envelope: float,
    omega_radps: float,
) -> float:
    r"""Largest power the motor may recuperate at its speed [W] (a magnitude, >= 0).

    .. math:: P_{cap} = \min\left(P_{max},\ T_{cap}\,\omega\right),\qquad
              T_{cap} = \min(T_{max}, T_{env}(n))\ \text{if limited to the envelope, else}\ T_{max}

    Parameters
    ----------
    max_power_w : P_max, the recuperation power limit [W] (inf = none)
    max_torque_nm : T_max, the recuperation torque limit [N m] (inf = none)
    envelope_torque_nm : the motor's torque envelope at this speed [N m]
    limit_to_envelope : 1 to cap the torque at the envelope as well, 0 not to
    omega_radps : motor angular speed [rad/s]
    """
    cap_t = min(max_torque_nm, envelope_torque_nm) if limit_to_envelope > 0 else max_torque_nm
    cap_p = max_power_w
    if math.isfinite(cap_t):
        cap_p = min(cap_p, cap_t * omega_radps)
    return cap_p
