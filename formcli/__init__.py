"""formcli: model predictive control of leader-follower robot formations."""

__version__ = "0.1.0"
