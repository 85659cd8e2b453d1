"""Request and response bodies (pydantic, at the HTTP boundary only)."""

from __future__ import annotations

from pydantic import BaseModel, ConfigDict, Field


class GaitIn(BaseModel):
    """The gait fields of the protocol in SI-ish names. Fields left out keep their current
    values (the last acked gait, or the defaults)."""

    model_config = ConfigDict(extra="forbid", json_schema_extra={"example": {
        "freq_hz": 1.0, "tr_pwr": 0.3, "tr_rec": 0.5, "gamma0_deg": 0, "gamma1_deg": 90, "beta_pwr_deg": 90,
        "beta_rec_deg": 0, "scale_left": 1.0, "scale_right": 1.0, "stroke_plane_deg": 0}})

    freq_hz: float | None = Field(None, gt=0, le=5, description="fin beat frequency, Hz")
    tr_pwr: float | None = Field(None, gt=0, lt=1, description="power stroke, fraction of the cycle")
    tr_rec: float | None = Field(None, gt=0, lt=1, description="recovery stroke, fraction of the cycle")
    gamma0_deg: float | None = Field(None, ge=-90, le=90, description="sweep at the power stroke's start")
    gamma1_deg: float | None = Field(None, ge=-90, le=90, description="sweep at the power stroke's end")
    beta_pwr_deg: float | None = Field(None, ge=-90, le=90, description="feathering in the power stroke")
    beta_rec_deg: float | None = Field(None, ge=-90, le=90, description="feathering in the recovery")
    scale_left: float | None = Field(None, ge=0, le=2, description="left fin's sweep scale (turning)")
    scale_right: float | None = Field(None, ge=0, le=2, description="right fin's sweep scale (turning)")
    stroke_plane_deg: float | None = Field(None, ge=-90, le=90, description="0 rowing, 90 flapping")


class GaitAck(BaseModel):
    seq: int
    t_effective_s: float = Field(description="robot time at which the gait takes effect (a cycle boundary)")
    rtt_ms: float
    gait: dict[str, float]


class PoseIn(BaseModel):
    model_config = ConfigDict(extra="forbid", json_schema_extra={"example": {"angles_deg": [0, 30, -45, 0, -30, -45]}})
    angles_deg: list[float] = Field(min_length=6, max_length=6,
                                    description="servo angles L1 L2 L3 R1 R2 R3 ([Ry Rz Ry] joint angles), degrees")


class CommandAck(BaseModel):
    seq: int
    t_effective_s: float
    rtt_ms: float


class LinkIn(BaseModel):
    model_config = ConfigDict(extra="forbid", json_schema_extra={"example": {"url": "serial:///dev/rfcomm0?baud=57600"}})
    url: str = Field(min_length=1, max_length=2000)


class ControlIn(BaseModel):
    model_config = ConfigDict(extra="forbid")
    client_id: str = Field(min_length=1, max_length=64)
    label: str = Field("", max_length=64)
    force: bool = False


class ModelIn(BaseModel):
    model_config = ConfigDict(extra="forbid", json_schema_extra={"example": {
        "variant": "extended", "params": {"fin": {"force_scale": 0.8}}}})
    variant: str = Field("paper", pattern="^(paper|extended)$")
    params: dict = Field(default_factory=dict, description="overrides of FishParams, nested as GET /api/model shows")
