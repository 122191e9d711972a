"""Finding sensors by name (docs/design.md, "Sensors"): the registry, ``module:Class``, parameters.

A scenario's ``[[sensor]]`` tables name their kinds: a registered name — an entry point of the group
``usv_fleet.sensors``, which is how the built-ins (:mod:`world.sensors`) and any installed package
offer theirs — or ``module:Class``, the module possibly beside the scenario file. A scenario with
no ``[[sensor]]`` table senses with ``neighbours`` alone, of its ``[sensing]`` table's range and
noise (which are also the defaults of a ``neighbours`` table's). Every failure is a
:class:`fleet.sensor.SensorError` with one line naming the sensor and, for a parameter, the field.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path
from typing import Any

import msgspec

from fleet.disturbance import stream
from fleet.plugins import Found, Kind
from fleet.protocol import MAX_READINGS_BYTES
from fleet.scenario import Scenario, SensorTable
from fleet.sensor import Sensor, SensorContext, SensorError, SensorParams, SensorSpec

__all__ = ["NEIGHBOURS", "SENSORS", "Fitted", "Suite", "observation_schema", "sensors_of", "specs_of"]

NEIGHBOURS = "neighbours"  # the built-in that fills obs.neighbours; the others fill obs.sensors[<name>]
SENSORS = Kind("sensor", "usv_fleet.sensors", Sensor, SensorError, "sense", SensorParams)
READING_KEY_BYTES = 72  # a reading's key in obs.sensors (a name at its longest) and its map's header


@dataclass(frozen=True)
class Fitted:
    """One ``[[sensor]]`` of a scenario, found and with its parameters validated."""

    table: SensorTable
    found: Found
    params: SensorParams

    @property
    def fills_neighbours(self) -> bool:
        return self.table.kind == NEIGHBOURS

    def build(self, scenario: Scenario) -> Sensor:
        """The sensor of a run, with its own stream (one that cannot be built: SensorError)."""
        name = self.table.name
        ctx = SensorContext(name, self.params, stream(scenario.seed, f"sensor/{name}"), scenario.model.params(),
                            tuple(scenario.ids), scenario.sim.dt_control)
        return SENSORS.construct(self.found, ctx, name)

    def record(self) -> dict[str, Any]:
        """What the log keeps of it: its kind's name, source, package and version, its parameters."""
        return {**self.found.record(self.params), "sensor": self.table.name}


@dataclass(frozen=True)
class Suite:
    """Every sensor of a scenario, in its order: ready to build, once per run."""

    sensors: tuple[Fitted, ...] = ()

    def build(self, scenario: Scenario) -> list[tuple[Fitted, Sensor]]:
        return [(f, f.build(scenario)) for f in self.sensors]

    def specs(self) -> dict[str, SensorSpec]:
        """Every sensor that fills ``obs.sensors`` by its name, as its vessel knows it: the observation's parts."""
        return {f.table.name: SensorSpec(f.table.kind, f.found.cls.Reading, f.params.model_dump(mode="json"))
                for f in self.sensors if not f.fills_neighbours}

    def readings(self) -> dict[str, type[msgspec.Struct]]:
        """The ``Reading`` of every sensor that fills ``obs.sensors``, by its name."""
        return {name: spec.reading for name, spec in self.specs().items()}

    def record(self) -> list[dict[str, Any]]:
        return [f.record() for f in self.sensors]


def observation_schema(suite: Suite) -> dict[str, Any]:
    """The JSON Schema of an observation of a scenario with these sensors: ``Obs``'s, its ``sensors``
    holding exactly each sensor's reading by its name (none: left out of the observation)."""
    from fleet.protocol import Obs, json_schema

    schema = json_schema(Obs)
    readings = suite.readings()
    if not readings:
        schema["properties"].pop("sensors", None)
        return schema
    refs, defs = msgspec.json.schema_components(list(readings.values()), ref_template="#/$defs/{name}")
    schema["$defs"] = {**schema.get("$defs", {}), **defs}
    schema["properties"]["sensors"] = {"title": "Sensors", "type": "object", "properties": dict(zip(readings, refs)),
                                       "required": list(readings), "additionalProperties": False}
    schema["required"] = [*schema.get("required", []), "sensors"]
    return schema


def specs_of(scenario: Scenario, beside: Path | None = None) -> dict[str, SensorSpec]:
    """What a vessel knows of its sensors (:meth:`Suite.specs`); a scenario without ``[[sensor]]``
    tables has only ``neighbours``, which fills no part of its own: nothing to find or build."""
    return sensors_of(scenario, beside).specs() if scenario.sensor else {}


def tables_of(scenario: Scenario) -> tuple[SensorTable, ...]:
    """The scenario's ``[[sensor]]`` tables, or the one ``neighbours`` of its ``[sensing]``."""
    return scenario.sensor or (SensorTable(kind=NEIGHBOURS, name=NEIGHBOURS),)


def sensors_of(scenario: Scenario, beside: Path | None = None) -> Suite:
    """The scenario's sensors, found, their parameters checked, built once, and what they add to an
    observation bounded by the wire's cap (``beside``: the scenario's folder, for a ``module:Class``
    kind). ``neighbours`` fills the observation's one place for them: a second is refused."""
    s = scenario.sensing
    if sum(t.kind == NEIGHBOURS for t in scenario.sensor) > 1:
        raise SensorError("sensor 'neighbours': given twice (the observation has one place for the neighbours)")
    fitted = []
    for k, table in enumerate(tables_of(scenario)):
        found = SENSORS.find(table.kind, beside)
        if found.cls.sense is Sensor.sense:
            raise SensorError(f"sensor {table.kind!r}: {found.cls.__name__} does not define sense")
        if not (isinstance(found.cls.Reading, type) and issubclass(found.cls.Reading, msgspec.Struct)):
            raise SensorError(f"sensor {table.kind!r}: {found.cls.__name__}.Reading is not a msgspec.Struct")
        given = table.params
        if table.kind == NEIGHBOURS:  # [sensing]'s range and noise, unless the table gives its own
            given = {"range": s.range, "noise_position": s.noise_position, "noise_heading": s.noise_heading} | given
        fitted.append(Fitted(table, found, SENSORS.params(found, given, f"sensor[{k}]")))
    suite = Suite(tuple(fitted))
    built = suite.build(scenario)  # one that cannot be built fails here, before anything starts
    parts = [(f, sensor.max_bytes() + READING_KEY_BYTES) for f, sensor in built if not f.fills_neighbours]
    bound = sum(b for _, b in parts)
    if bound > MAX_READINGS_BYTES:
        biggest = max(parts, key=lambda fb: fb[1])[0]
        raise SensorError(f"sensor {biggest.table.name!r}: its readings could reach {bound} bytes an observation, over "
                          f"the wire's cap of {MAX_READINGS_BYTES} (fewer beams, or a sensor less)")
    return suite
