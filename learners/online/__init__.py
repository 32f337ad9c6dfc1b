"""On-line prediction: the learners' side of the lab PC daemon.

`Predictor` (learners.online.predictor) is a consumer of the daemon's 100 Hz stream that runs a
learner plugin's ``step`` on every tick inside a trial, safely (a budget, limits, a latched safety
stop), and answers the control socket's ``model.load`` / ``model.unload`` / ``prediction.enable``.
learners.online.output is what it publishes: the fixed binary UDP datagram for a robot controller
(codec and sender) and the optional Lab Streaming Layer outlets. daq knows none of this: it offers
consumers an interface (daq.consumers), and the ``rhhi`` console script plugs a Predictor in.
"""

from learners.online.output import decode_datagram, encode_datagram
from learners.online.predictor import Predictor, install_predictor, parse_frames, predictions_for_trial

__all__ = [
    "Predictor",
    "decode_datagram",
    "encode_datagram",
    "install_predictor",
    "parse_frames",
    "predictions_for_trial",
]
