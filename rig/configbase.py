"""The pydantic bases of every rig config: no unknown keys, no inf or NaN; a device's, which refuses the kinds that
modes replaced.
"""

from __future__ import annotations

from pydantic import BaseModel, ConfigDict, model_validator

LEGACY_KINDS = ("virtual", "real")  # before modes: each device was "real" or "virtual"


class ConfigModel(BaseModel):
    model_config = ConfigDict(extra="forbid", allow_inf_nan=False)


class DeviceConfig(ConfigModel):
    @model_validator(mode="before")
    @classmethod
    def _legacy_kind(cls, data: object) -> object:
        if isinstance(data, dict) and data.get("kind") in LEGACY_KINDS:
            raise ValueError(f"kind = {data['kind']!r} is gone: set the rig's mode (top-level mode = \"hardware\", "
                             "\"twin\" or \"sim\") and leave kind out, or name the implementation")
        return data
