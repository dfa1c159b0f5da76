"""Control: the sliding-mode laws (eq. 23, 25, 32, 33) and the command filter that feeds the
attitude loop with the desired angles' derivatives."""

from quadsmc.control.command_filter import (
    command_filter_init,
    command_filter_matrices,
    command_filter_output,
    command_filter_step,
)
from quadsmc.control.smc import (
    SMC,
    SW_SAT,
    SW_SIGN,
    SW_TANH,
    SWITCHING_CODES,
    SMCConfig,
    SMCSpec,
    attitude_law,
    position_law,
    smc_channel,
    smc_config,
    switch,
)

__all__ = [
    "SMC",
    "SMCConfig",
    "SMCSpec",
    "SWITCHING_CODES",
    "SW_SAT",
    "SW_SIGN",
    "SW_TANH",
    "attitude_law",
    "command_filter_init",
    "command_filter_matrices",
    "command_filter_output",
    "command_filter_step",
    "position_law",
    "smc_channel",
    "smc_config",
    "switch",
]
