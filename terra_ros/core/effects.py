"""Physics the declared model lacks, injected into the virtual testbed.

An effect is any object with these methods (vectorised over time arrays; all optional
through :class:`Effect`'s neutral defaults):

* ``stress_scale(t_s, x_m, wheel_angle_rad)`` -> factor on the static soil stress
  (density variation, a change of soil: sigma0 scales with gamma*k'phi when c = 0)
* ``extra_pressure_Pa(t_s, x_m, wheel_angle_rad)`` -> uniform pressure added like A sin()
* ``sinkage_offset_m(t_s, x_m, wheel_angle_rad)`` -> added to z where the soil forces are
  evaluated (runout/eccentricity: +e sin(angle); progressive excavation: -rate*t)
* ``guide_friction`` -> None, or a scalar function f(v_m_s, net_force_N) -> friction force
  [N] opposing the rig's vertical motion (stiction/Coulomb friction in the guide).

``x_m`` is the distance travelled over the terrain, for terrain-fixed effects.
The testbed's measured normal force stays the soil force Fz; guide friction acts on the rig.
"""
from __future__ import annotations

import numpy as np


class Effect:
    name = "effect"
    guide_friction = None

    def stress_scale(self, t_s, x_m, wheel_angle_rad):
        return np.ones_like(np.asarray(t_s, float))

    def extra_pressure_Pa(self, t_s, x_m, wheel_angle_rad):
        return np.zeros_like(np.asarray(t_s, float))

    def sinkage_offset_m(self, t_s, x_m, wheel_angle_rad):
        return np.zeros_like(np.asarray(t_s, float))
