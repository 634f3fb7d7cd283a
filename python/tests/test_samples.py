"""The samples' ctypes layout against the C header the Rust build writes
(include/ctc_samples.h, `ctc header`), compiled by the C compiler."""

import ctypes
import re
import subprocess
from pathlib import Path

from ctc_plant import samples

HEADER = Path(__file__).resolve().parents[2] / "include" / "ctc_samples.h"


def c_layout(tmp_path):
    """sizeof, alignof and every offsetof of both structs, as the C compiler lays them out."""
    lines = []
    for cls, c_name in ((samples.StateSample, "CtcStateSample"), (samples.CommandSample, "CtcCommandSample")):
        lines.append(f'printf("{cls.__name__} size %zu align %zu\\n", sizeof({c_name}), _Alignof({c_name}));')
        for name, _ in cls._fields_:
            lines.append(f'printf("{cls.__name__}.{name} %zu\\n", offsetof({c_name}, {name}));')
    program = tmp_path / "layout.c"
    program.write_text(
        f'#include <stddef.h>\n#include <stdio.h>\n#include "{HEADER}"\nint main(void) {{\n'
        + "\n".join(lines)
        + "\nreturn 0;\n}\n"
    )
    exe = tmp_path / "layout"
    subprocess.run(["cc", "-std=c11", "-o", str(exe), str(program)], check=True)
    return subprocess.run([str(exe)], check=True, capture_output=True, text=True).stdout


def test_the_samples_have_the_c_headers_layout(tmp_path):
    expected = []
    for cls in (samples.StateSample, samples.CommandSample):
        expected.append(f"{cls.__name__} size {ctypes.sizeof(cls)} align {ctypes.alignment(cls)}")
        expected += [f"{cls.__name__}.{name} {getattr(cls, name).offset}" for name, _ in cls._fields_]
    assert c_layout(tmp_path).split("\n")[:-1] == expected


def test_type_names_capacities_and_status_codes_are_the_headers():
    text = HEADER.read_text()

    def define(name):
        return re.search(rf"#define {name} (\S+)", text).group(1)

    assert define("CTC_STATE_SAMPLE_TYPE_NAME").strip('"') == samples.StateSample.type_name()
    assert define("CTC_COMMAND_SAMPLE_TYPE_NAME").strip('"') == samples.CommandSample.type_name()
    assert int(define("CTC_MAX_N")) == samples.MAX_N
    assert int(define("CTC_MAX_M")) == samples.MAX_M
    assert int(define("CTC_MAX_L")) == samples.MAX_L
    codes = {m.group(1).lower().replace("_", "-"): int(m.group(2)) for m in re.finditer(r"CTC_COMMAND_STATUS_(\w+) = (\d+)", text)}
    assert codes == {name: code for code, name in samples.COMMAND_STATUS.items()}
    assert int(re.search(r"CTC_PLANT_STATUS_FINISHED = (\d+)", text).group(1)) == samples.PLANT_FINISHED


def test_a_malformed_sample_differs_where_it_says():
    short = samples.malformed_state_sample("wrong-size")
    assert ctypes.sizeof(short) == ctypes.sizeof(samples.StateSample) - 2 * 8
    assert short.type_name() == samples.StateSample.type_name()
    renamed = samples.malformed_state_sample("wrong-type-name")
    assert ctypes.sizeof(renamed) == ctypes.sizeof(samples.StateSample)
    assert renamed.type_name() != samples.StateSample.type_name()
