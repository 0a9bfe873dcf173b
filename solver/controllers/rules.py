"""The rule-based controllers: no control (static), the base case (BC: fixed settings) and the
equal filling degree rule (EFD).

BC and EFD take their parameters from the network's description (``[controllers.bc]``,
``[controllers.efd]``; Astlingen's are those of the benchmark); a network whose description says
``"none"`` has no such controller (:func:`unavailable` says why).
"""

from __future__ import annotations

from typing import TYPE_CHECKING

import numpy as np

from solver.controllers.base import Action
from solver.network import Network

if TYPE_CHECKING:
    from solver.forecast import ForecastWindow


class ControllerUnavailable(ValueError):
    """A controller the network's description does not provide (``"none"``)."""


def unavailable(name: str, network: Network) -> str | None:
    """Why controller ``name`` cannot run on ``network`` (None: it can)."""
    if name == "bc" and network.bc_settings is None:
        return f'network {network.name} has no base case: [controllers.bc] is "none"'
    if name == "efd" and network.efd is None:
        return (
            f'network {network.name} has no equal-filling-degree rule: [controllers.efd] is "none"'
        )
    if name in ("mpc", "ccmpc") and not network.controlled:
        return (
            f"network {network.name} has no controlled tank ([[tanks]] controlled = true): "
            "nothing for an MPC to operate"
        )
    return None


class StaticController:
    """No control: every controlled orifice fully open."""

    name = "static"
    horizon = 1

    def __init__(self, network: Network) -> None:
        self.settings = {t.orifice.name: 1.0 for t in network.controlled}

    def reset(self) -> None:
        pass

    def act(self, volumes: np.ndarray, t: float, forecast: ForecastWindow) -> Action:
        return Action(dict(self.settings))


class BaseCaseController(StaticController):
    """The base case: fixed throttle settings (``[controllers.bc]`` of the description)."""

    name = "bc"

    def __init__(self, network: Network, settings: dict[str, float] | None = None) -> None:
        if settings is None:
            if network.bc_settings is None:
                raise ControllerUnavailable(unavailable("bc", network))
            settings = network.bc_settings
        self.settings = dict(settings)
        missing = {t.orifice.name for t in network.controlled} - set(self.settings)
        if missing:
            raise ValueError(f"base case settings missing for {sorted(missing)}")


class EFDController:
    """Equal filling degree: when any controlled tank is above the trigger depth, the fullest
    tank's orifice opens fully and the emptiest one's throttles; otherwise base case."""

    name = "efd"
    horizon = 1

    def __init__(
        self,
        network: Network,
        base: dict[str, float] | None = None,
        throttle: dict[str, float] | None = None,
        trigger_depth: float | None = None,
    ) -> None:
        """Parameters not given come from ``[controllers.efd]`` of the description."""
        self.network = network
        efd = network.efd
        if efd is not None:
            base = efd.base if base is None else base
            throttle = efd.throttle if throttle is None else throttle
            trigger_depth = efd.trigger_depth if trigger_depth is None else trigger_depth
        if base is None or throttle is None or trigger_depth is None:
            raise ControllerUnavailable(unavailable("efd", network))
        self.base, self.throttle, self.trigger = dict(base), dict(throttle), trigger_depth
        self.idx = [network.tank_index[t.name] for t in network.controlled]

    def reset(self) -> None:
        pass

    def act(self, volumes: np.ndarray, t: float, forecast: ForecastWindow) -> Action:
        tanks = self.network.controlled
        settings = {tk.orifice.name: self.base[tk.orifice.name] for tk in tanks}
        depth = np.array([tk.depth(volumes[i]) for i, tk in zip(self.idx, tanks, strict=True)])
        if (depth > self.trigger).any():
            fill = np.array(
                [volumes[i] / tk.max_volume for i, tk in zip(self.idx, tanks, strict=True)]
            )
            full, empty = int(np.argmax(fill)), int(np.argmin(fill))
            settings[tanks[full].orifice.name] = 1.0
            if empty != full:
                settings[tanks[empty].orifice.name] = self.throttle[tanks[empty].orifice.name]
        return Action(settings)
