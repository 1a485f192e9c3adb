"""Ideal-gas properties of the working gases known by name.

Values: ratio of specific heats gamma = cp/cv at about 300 K and the specific gas constant
r = R_u / M with R_u = 8.314462618 J/(mol K) and the molar masses of the NIST Chemistry WebBook.
"""

from __future__ import annotations

from dataclasses import dataclass

R_UNIVERSAL = 8.314462618  # J/(mol K), CODATA 2018


@dataclass(frozen=True)
class GasProperties:
    gamma: float
    gas_constant: float  # J/(kg K)

    @property
    def cv(self) -> float:
        """Specific heat at constant volume cv = r / (gamma - 1), J/(kg K)."""
        return self.gas_constant / (self.gamma - 1.0)

    @property
    def cp(self) -> float:
        """Specific heat at constant pressure cp = gamma r / (gamma - 1), J/(kg K)."""
        return self.gamma * self.gas_constant / (self.gamma - 1.0)


def _from_molar_mass(gamma: float, molar_mass_g_per_mol: float) -> GasProperties:
    return GasProperties(gamma, R_UNIVERSAL / (molar_mass_g_per_mol * 1e-3))


GAS_LIBRARY: dict[str, GasProperties] = {
    "air": _from_molar_mass(1.400, 28.9647),
    "nitrogen": _from_molar_mass(1.400, 28.0134),
    "helium": _from_molar_mass(1.667, 4.002602),
    "argon": _from_molar_mass(1.667, 39.948),
    "co2": _from_molar_mass(1.289, 44.0095),
}
