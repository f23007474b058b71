"""The run file's layout: one definition that the recorder writes, inspect reads and docs print.

`python -m lab.schema > docs/hdf5_schema.md` regenerates the document; a test keeps them equal.
"""

from __future__ import annotations

from dataclasses import dataclass

SCHEMA_VERSION = "2.2"
NEXUS_SIGNAL = "displacement"
NEXUS_AUXILIARY = ("voltage_command", "voltage_monitor", "current_monitor")


@dataclass(frozen=True)
class Field:
    name: str
    units: str
    dtype: str
    doc: str


ROOT_ATTRS: tuple[Field, ...] = (
    Field("schema_version", "", "str", f"layout version ({SCHEMA_VERSION})"),
    Field("protocol", "", "str", "the protocol file's text"),
    Field("protocol_name", "", "str", "the protocol's name"),
    Field("protocol_kind", "", "str", "`bending_ramp`, `sinusoid` or `step_hold`"),
    Field("bench", "", "str", "the bench file's text"),
    Field("actuator", "", "str", "the actuator as TOML (table `[actuator]`, SI)"),
    Field("instruments", "", "str", "instrument identities, JSON object"),
    Field("software_version", "", "str", "version of this software"),
    Field("run_id", "", "str", "unique id of the run"),
    Field("start_time", "", "str", "ISO 8601, UTC"),
    Field("clock", "", "str", "`real` or `virtual` (simulated bench)"),
    Field("bench_resolved", "", "str", "the bench as the run used it, JSON: every table's values (SI) with "
          "`units` (key -> unit) and the resolved `actuator`"),
    Field("package_versions", "", "str", "versions of the packages the run used, JSON"),
    Field("metadata_sha256", "", "str", "SHA-256 (hex) of every other text root attribute and of `plan/segments`, "
          "JSON object name -> digest, written at the start; `lab inspect --verify`, `lab fit` and `lab report` "
          "check it"),
    Field("acquisition", "", "str", "how the samples were timed, JSON: `clock` `daq` (every sample on the DAQ's "
          "sample clock at `rate` S/s, read in blocks of `block` s) or `software` (polled); `protocol_rate`; "
          "`unmonitored_acknowledged` (a hardware bench without monitors, run with `--unmonitored`); "
          "`uncommissioned_acknowledged` (a rig without a passing commissioning record, run with `--uncommissioned`)"),
    Field("flush_interval", "s", "f8", "samples reach the disk at least this often"),
    Field("writer_pid", "", "i8", "process id of the writer (inspect uses it to tell running from interrupted)"),
    Field("writer_host", "", "str", "host name of the writer"),
    Field("sample", "", "str", "the specimen's id (`lab run --sample`, `[meta] sample`; empty if not given)"),
    Field("operator", "", "str", "who ran it (`--operator`, `[meta] operator`; empty if not given)"),
    Field("note", "", "str", "free text (`--note`, `[meta] note`)"),
    Field("tags", "", "str", "JSON list of tags (`--tag`, repeatable; `[meta] tags`)"),
    Field("NX_class", "", "str", "`NXroot`: the file is also a NeXus file (see `entry` below)"),
    Field("default", "", "str", "`entry`: where a NeXus reader finds the default plot"),
)

REASON_BYTES = 4096
STATUS: tuple[Field, ...] = (
    Field("state", "", "S16", "`running` while writing; `completed`, `aborted` or `failed` at the end"),
    Field("reason", "", f"S{REASON_BYTES}", "why the run ended (a protocol's end, a stop criterion, an interlock, "
          "an error), UTF-8"),
    Field("end_time", "", "S40", "ISO 8601, UTC (empty while running or after a crash)"),
    Field("time_zero", "", "S40", "ISO 8601, UTC: the wall time at sample time 0, taken once the run is armed "
          "(empty if it never started)"),
    Field("n_samples", "", "i8", "samples written (set at the end)"),
    Field("peak_command", "V", "f8", "largest voltage command of the run (set at the end)"),
    Field("stop_kind", "", "S24", "why the run stopped, one of STOP_KINDS (below)"),
)

STOP_KINDS: dict[str, str] = {
    "": "not stopped yet (running, or the writer died)",
    "protocol_finished": "the plan ran to its end",
    "breakdown": "the film broke down (monitor collapsed with current)",
    "laser_lost": "the laser's invalid-reading streak (the spot walked off the actuator)",
    "laser_link": "the laser link lost readings in a row (timeouts, garbled or dropped replies)",
    "too_few_valid": "completed, but fewer valid laser readings than the protocol's minimum",
    "output_lost": "the amplifier output collapsed with no current (tripped or disabled)",
    "shorted": "the output never rose in the run, drawing current: a film broken before it (or at its first step), "
               "or a wiring fault",
    "current_trip": "the current exceeded the protocol's trip",
    "monitor": "the voltage monitor departed from the command",
    "interrupted": "a signal (Ctrl-C, SIGTERM, SIGHUP, ...)",
    "operator": "the operator declined or did not answer a prompt in time",
    "watchdog": "the watchdog was lost or tripped",
    "refused": "a safety refusal (a limit, an unverified setting)",
    "instrument_lost": "an instrument's link was lost",
    "instrument_error": "an instrument error (a SCPI error, a timeout)",
    "write_error": "the run file could not be written",
    "bug": "an unexpected error in the software",
}

SEGMENTS: tuple[Field, ...] = (
    Field("kind", "", "S8", "`level`, `waveform` or `sine`"),
    Field("label", "", "S48", "what the segment is (e.g. `3.5 kV`, `10 Hz`)"),
    Field("start", "s", "f8", "planned start from the run's start (operator prompts and uploads shift it later)"),
    Field("duration", "s", "f8", "planned duration"),
    Field("level", "V", "f8", "level segments: the command"),
    Field("peak", "V", "f8", "the segment's largest command"),
    Field("frequency", "Hz", "f8", "sine segments: the drive frequency (0 otherwise)"),
    Field("low", "V", "f8", "sine segments: the low level"),
    Field("high", "V", "f8", "sine segments: the high level"),
    Field("cycles", "1", "i8", "sine segments: whole cycles"),
    Field("ramp", "s", "f8", "sine segments: the ramp from and to 0 V around a raised low level"),
    Field("laser_distance", "m", "f8", "the spot's planned distance from the clamp (NaN if none)"),
    Field("move_laser", "1", "i1", "1 if the operator moves the spot before the segment"),
    Field("laser_distance_sigma", "m", "f8", "1σ of the spot's distance (the protocol's distance_sigma; NaN if none)"),
    Field("samples", "1", "i8", "planned samples"),
)

SAMPLES: tuple[Field, ...] = (
    Field("time", "s", "f8", "from the run's start, when the sample was taken"),
    Field("time_planned", "s", "f8", "from the run's start, when the plan wanted it (late samples show the lag; "
          "samples due after their segment's end are skipped, so a segment ends on the clock; NaN for the "
          "reading recorded when an interlock acted between samples)"),
    Field("voltage_command", "V", "f8", "commanded voltage at the amplifier output"),
    Field("voltage_monitor", "V", "f8", "amplifier voltage monitor, scaled to the output (NaN if not measured)"),
    Field("current_monitor", "A", "f8", "amplifier current monitor, scaled (NaN if not measured)"),
    Field("displacement", "m", "f8", "laser reading (NaN where the reading was invalid or over range)"),
    Field("laser_distance", "m", "f8", "the spot's distance from the clamp (NaN if no laser position applies)"),
    Field("laser_state", "1", "i1", "0 valid, 1 invalid (no target), 2 over range high, 3 over range low"),
    Field("segment", "1", "i4", "index of the protocol segment the sample belongs to"),
)

EVENTS: tuple[Field, ...] = (
    Field("time", "s", "f8", "from the run's start"),
    Field("message", "", "str", "what happened (segment start, laser moved, interlock, ...)"),
)

LASER_SERIAL: tuple[Field, ...] = (
    Field("time", "s", "f8", "from the run's start, when the serial reading returned"),
    Field("displacement", "m", "f8", "the LK-G3000's serial reading (NaN where invalid, over range or lost)"),
    Field("laser_state", "1", "i1", "as in `samples`; 4: lost on the link"),
)

LASER_STATE_CODES = {"valid": 0, "invalid": 1, "over_range_high": 2, "over_range_low": 3}


def markdown() -> str:
    def table(fields: tuple[Field, ...], head: str) -> list[str]:
        rows = [f"| {head} | units | type | meaning |", "|---|---|---|---|"]
        rows += [f"| `{f.name}` | {f.units or '–'} | {f.dtype} | {f.doc} |" for f in fields]
        return rows

    out = [f"# Run file layout (HDF5, schema {SCHEMA_VERSION})", "",
           "Generated by `python -m lab.schema` from `lab/schema.py`, which the recorder and `lab inspect` use.",
           "One file per run, never overwritten. SI units; every dataset has a `units` attribute.", "",
           "While the run goes on the file is in SWMR mode and samples are flushed at least every",
           "`flush_interval` seconds. After a crash or `kill -9` it still opens (with h5py:",
           "`h5py.File(path, 'r', swmr=True)`; `lab inspect` does this itself) and holds every sample up to",
           "the last flush; its `status/state` stays `running` and `lab inspect` reports it as interrupted.",
           "The sample count is the length of the shortest dataset in `samples` (the datasets are",
           "extended together; a kill between two extensions leaves at most one flush uneven).", "",
           "## Root attributes", ""]
    out += table(ROOT_ATTRS, "attribute")
    out += ["", "## Group `status` (scalar datasets, written at the end of the run like any sample)", "",
            "Written under SWMR, so a concurrent reader cannot block the end of a run, and allocated when",
            "the file is created, so a full disk cannot. If the file could not take the ending, it is in",
            "the sidecar `<file>.status.json`; a watchdog's actions are in `<file>.watchdog.log`.", ""]
    out += table(STATUS, "dataset")
    out += ["", "`stop_kind` values:", ""]
    out += [f"- `{k or '(empty)'}`: {v}" for k, v in STOP_KINDS.items()]
    out += ["", "## Dataset `plan/segments` (compound, one row per planned segment; `units` attribute: field -> unit)",
            ""]
    out += table(SEGMENTS, "field")
    out += ["", "## Group `samples` (equal-length 1-D datasets, chunked, extendable, fletcher32 checksums)", ""]
    out += table(SAMPLES, "dataset")
    out += ["", "## Group `events`", ""]
    out += table(EVENTS, "dataset")
    out += ["", "## Group `laser_serial` (hardware-clocked runs: the serial reading, polled slowly beside the DAQ's",
            "analog one, a cross-check of `acquisition.laser_scale`; empty on a polled run)", ""]
    out += table(LASER_SERIAL, "dataset")
    out += ["", "## Group `entry` (NeXus `NXentry`, `default` = `data`)", "",
            "`entry/data` is an `NXdata` group of soft links into `samples` (no copy): `signal` = `displacement`,",
            "`axes` = `time`, `auxiliary_signals` = the voltage command and the two monitors, so that generic",
            "HDF5 and NeXus viewers (h5web, silx, nexpy) plot a run with no help.", ""]
    out += ["", "## Group `analysis` (written by `lab fit`, never altering `samples`)", "",
            "One subgroup per fit (`analysis/fit_<n>`), fitted in measurement space (`space`: laser reading):",
            "attributes `<name>`, `<name>_sigma`, `<name>_lower`/`_upper` (68 % profile interval) and",
            "`<name>_units` per free parameter, `result` (JSON: parameters, nuisance parameters with their",
            "priors, censoring, correlation, goodness of fit, predicted failure), `sources`; datasets",
            "`voltage` (V), `reading` (m), `reading_sigma` (m), `fitted_reading` (m), `position` (laser position",
            "index of each point).", ""]
    return "\n".join(out)


if __name__ == "__main__":
    print(markdown(), end="")
