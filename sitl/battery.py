"""A lumped battery: capacity drawn by a thrust-dependent current, with voltage sag."""

from __future__ import annotations

from sitl.vehicle_models import BatteryModel

CELL_FULL_V = 4.2
"""Open-circuit cell voltage when full [V]."""
CELL_EMPTY_V = 3.3
"""Open-circuit cell voltage when empty [V]."""


class Battery:
    """State of charge and terminal voltage of one vehicle's pack."""

    def __init__(self, model: BatteryModel) -> None:
        self.model = model
        self.consumed_mah = 0.0
        """Charge drawn since start [mAh]."""
        self.current_a = model.idle_current_a
        """Present current [A]."""

    @property
    def remaining(self) -> float:
        """State of charge [0..1]."""
        return max(0.0, 1.0 - self.consumed_mah / self.model.capacity_mah)

    @property
    def remaining_mah(self) -> float:
        """Charge left [mAh]."""
        return max(0.0, self.model.capacity_mah - self.consumed_mah)

    @property
    def voltage_v(self) -> float:
        """Terminal voltage under the present load [V]."""
        m = self.model
        cell = CELL_EMPTY_V + (CELL_FULL_V - CELL_EMPTY_V) * self.remaining
        return max(0.0, m.cells * cell - m.internal_resistance_ohm * self.current_a)

    def update(self, thrust_ratio: float, dt: float) -> None:
        """Draw current for `dt` [s] at `thrust_ratio` = thrust / hover thrust [-]."""
        m = self.model
        self.current_a = m.idle_current_a + m.hover_current_a * max(thrust_ratio, 0.0) ** 1.5
        self.consumed_mah += self.current_a * dt / 3.6
