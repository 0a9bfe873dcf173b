"""The rule-based controllers: no control (static), the Astlingen base case (BC) and the equal
filling degree rule (EFD)."""

from __future__ import annotations

import numpy as np

from solver.controllers.base import Action
from solver.forecast import ForecastWindow
from solver.network import Network

#: Astlingen base case (BC): fixed throttle settings.
BC_SETTINGS = {"V2": 0.2366, "V3": 0.6508, "V4": 0.3523, "V6": 0.4303}
#: Equal-filling-degree rule: throttle setting for the emptiest tank.
EFD_THROTTLE = {"V2": 0.1075, "V3": 0.3159, "V4": 0.1894, "V6": 0.1687}
EFD_TRIGGER_DEPTH = 1.0  # m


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
    """Astlingen base case: fixed throttle settings."""

    name = "bc"

    def __init__(self, network: Network, settings: dict[str, float] | None = None) -> None:
        self.settings = dict(settings or BC_SETTINGS)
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
        trigger_depth: float = EFD_TRIGGER_DEPTH,
    ) -> None:
        self.network = network
        self.base = dict(base or BC_SETTINGS)
        self.throttle = dict(throttle or EFD_THROTTLE)
        self.trigger = trigger_depth
        self.idx = [network.tank_index[t.name] for t in network.controlled]

    def reset(self) -> None:
        pass

    def act(self, volumes: np.ndarray, t: float, forecast: ForecastWindow) -> Action:
        tanks = self.network.controlled
        settings = {tk.orifice.name: self.base[tk.orifice.name] for tk in tanks}
        depth = np.array([volumes[i] / tk.area for i, tk in zip(self.idx, tanks, strict=True)])
        if (depth > self.trigger).any():
            fill = np.array(
                [volumes[i] / tk.max_volume for i, tk in zip(self.idx, tanks, strict=True)]
            )
            full, empty = int(np.argmax(fill)), int(np.argmin(fill))
            settings[tanks[full].orifice.name] = 1.0
            if empty != full:
                settings[tanks[empty].orifice.name] = self.throttle[tanks[empty].orifice.name]
        return Action(settings)
