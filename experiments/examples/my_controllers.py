"""The controller of docs/controllers.md, used by custom_controller.toml (the guide's example,
as written there; only blank lines added by the formatter)."""
# mypy: disable-error-code="no-untyped-def"

import numpy as np

from pdrbf_pin.controllers import Controller


class MyPD(Controller):
    kind = "my_pd"

    def __init__(self, nominal, kp, kd):
        super().__init__(nominal.n)
        self.kp, self.kd = np.asarray(kp, float), np.asarray(kd, float)

    def _torque(self, q, v, q_d, v_d, a_d):
        return self.kp * (q_d - q) + self.kd * (v_d - v)
