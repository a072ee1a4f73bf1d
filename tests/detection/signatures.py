"""True whole-belt signatures of degumming and gain errors, from the belt model (shared by the cause tests)."""
import numpy as np

from monitor.detection.observables import degumming_loss_factor_ratio, whole_belt_log
from monitor.physics.description import BeltDescription
from monitor.physics.laws import CombinedLaw

#: corners and middle of the laws' domain (M 0.75-1.5 mm, f 0.02-0.12 Hz)
POINTS = [(1.1, 0.07), (0.75, 0.12), (0.9, 0.11), (1.5, 0.12), (0.75, 0.02), (1.5, 0.02)]


def healthy_logs(M, f, T=20.0):
    return whole_belt_log(BeltDescription(), CombinedLaw.from_paper().predict(M, f, T).rubber(), M, f)


def signature(d=0.0, g=1.0, gain=0.0, M=1.1, f=0.07, T=20.0):
    """True (stiffness change, loss-factor change) of the whole belt, from the model."""
    belt = BeltDescription()
    healthy = CombinedLaw.from_paper().predict(M, f, T).rubber()
    r = whole_belt_log(belt, healthy.scaled(1 - d, 1 + g * d), M, f) - whole_belt_log(belt, healthy, M, f) + np.log1p(gain)
    return np.array([(r[0] + r[1]) / 2, r[2] - r[1]])


def ratio_at(M, f, T=20.0):
    """The g = 0 loss-factor ratio a healthy belt's observables imply at (M, f, T)."""
    return float(degumming_loss_factor_ratio(healthy_logs(M, f, T), f, BeltDescription()))
