"""Sizing an exported C policy for a Cortex-M4F: cross-compiled size and instructions per ``qa_step`` under QEMU.

- :func:`arm_build` compiles the policy with Debian's ``gcc-arm-none-eabi`` (:data:`ARM_FLAGS`) and links two
  bare-metal images for QEMU's ``mps2-an386`` board (Cortex-M4 with FPU; code at 0x0, RAM at 0x20000000): a
  *size image* (vector table, reset handler, one ``qa_reset`` + ``qa_step``: the policy plus the libm it pulls in)
  and a *trace image* that replays a recorded episode's observations through ``qa_step``.
- :func:`measure` reads the sizes (``arm-none-eabi-size``; ``-fstack-usage`` for the stack) and runs the trace
  image under ``qemu-system-arm -icount shift=SHIFT``: with ``-icount`` every instruction advances the virtual
  clock by 2^SHIFT ns, so the SysTick (counting the board's CPU clock) measures instructions; the harness
  calibrates ticks per instruction on a block of 1000 ``nop``s and subtracts the cost of reading the timer.
  The harness also compares the ARM build's actions with the Python policy's on the same observations.

QEMU counts instructions, not cycles: :func:`cycle_estimate` weights the instructions a few steps execute (QEMU's
execution log, one instruction per block) with the Cortex-M4 TRM's cycle counts, zero-wait-state memory assumed,
and the resulting cycles per instruction turn the measured instruction count into a cycle estimate.
"""

from __future__ import annotations

import re
import shutil
import subprocess
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from controllers.c_source import c_array

ARM_FLAGS = ("-mcpu=cortex-m4", "-mthumb", "-mfpu=fpv4-sp-d16", "-mfloat-abi=hard", "-O2")
"""The Cortex-M4F build (hard-float FPv4-SP; GNU C's default contraction lets the compiler fuse a·b + c)."""
QEMU_MACHINE = "mps2-an386"
ICOUNT_SHIFT = 10
"""``-icount shift``: 1024 virtual ns per instruction, ≈ 25.6 SysTick ticks at the board's 25 MHz clock."""
CLOCK_HZ = 168e6
"""The flight controller clock the time estimates are for (STM32F405/F407 class)."""

_LINKER = """\
MEMORY {
  CODE (rx) : ORIGIN = 0x00000000, LENGTH = 4M
  RAM (rwx) : ORIGIN = 0x20000000, LENGTH = 4M
}
ENTRY(reset_handler)
SECTIONS {
  .text : { KEEP(*(.vectors)) *(.text*) *(.rodata*) . = ALIGN(4); } > CODE
  .ARM.exidx : { *(.ARM.exidx*) } > CODE
  _sidata = LOADADDR(.data);
  .data : { _sdata = .; *(.data*) . = ALIGN(4); _edata = .; } > RAM AT > CODE
  .bss (NOLOAD) : { _sbss = .; *(.bss*) *(COMMON) . = ALIGN(4); _ebss = .; } > RAM
  _estack = ORIGIN(RAM) + LENGTH(RAM);
}
"""

_STARTUP = """\
#include <stdint.h>
#include <string.h>
extern uint32_t _sidata, _sdata, _edata, _sbss, _ebss, _estack;
int main(void);
void reset_handler(void);
static void halt(void) { for (;;) {} }
__attribute__((section(".vectors"), used)) static const void *const vectors[16] = {
    &_estack, (void *)reset_handler, (void *)halt, (void *)halt, (void *)halt, (void *)halt, (void *)halt,
    0, 0, 0, 0, (void *)halt, (void *)halt, 0, (void *)halt, (void *)halt};
static int semihost(int op, const void *arg) {
    register int r0 __asm__("r0") = op;
    register const void *r1 __asm__("r1") = arg;
    __asm__ volatile("bkpt 0xAB" : "+r"(r0) : "r"(r1) : "memory");
    return r0;
}
void qa_print(const char *s) { semihost(0x04, s); }
void qa_exit(void) {
    static const uint32_t block[2] = {0x20026u, 0u}; /* ADP_Stopped_ApplicationExit, status 0 */
    semihost(0x20, block);                           /* SYS_EXIT_EXTENDED */
    semihost(0x18, (const void *)0x20026);           /* SYS_EXIT */
    halt();
}
void reset_handler(void) {
    memcpy(&_sdata, &_sidata, (size_t)((char *)&_edata - (char *)&_sdata));
    memset(&_sbss, 0, (size_t)((char *)&_ebss - (char *)&_sbss));
    *(volatile uint32_t *)0xE000ED88 |= 0xFu << 20; /* CPACR: full access to CP10/CP11 (the FPU) */
    __asm__ volatile("dsb\\n isb");
    main();
    qa_exit();
}
"""

_SIZE_MAIN = """\
#include "{name}.h"
static float state_buf[1024];
static volatile float sink[3];
static const volatile float obs[QA_OBS_DIM];
int main(void) {{
    float action[3];
    if (qa_state_size() > sizeof state_buf) return 1;
    qa_reset(state_buf);
    qa_step(state_buf, (const float *)obs, action);
    for (int j = 0; j < 3; ++j) sink[j] = action[j];
    return 0;
}}
"""

_TRACE_MAIN = """\
#include <stdint.h>
#include "{name}.h"
#include "trace.h"
void qa_print(const char *s);
#define SYST_CSR (*(volatile uint32_t *)0xE000E010)
#define SYST_RVR (*(volatile uint32_t *)0xE000E014)
#define SYST_CVR (*(volatile uint32_t *)0xE000E018)
static float state_buf[1024];
static void put(const char *key, uint32_t v) {{
    char buf[48], *p = buf + sizeof buf - 1;
    *p = 0; *--p = '\\n';
    do {{ *--p = (char)('0' + v % 10u); v /= 10u; }} while (v);
    *--p = ' ';
    for (int i = (int)__builtin_strlen(key) - 1; i >= 0; --i) *--p = key[i];
    qa_print(p);
}}
static uint32_t elapsed(uint32_t t0, uint32_t t1) {{ return (t0 - t1) & 0xFFFFFFu; }}
int main(void) {{
    float action[3];
    if (qa_state_size() > sizeof state_buf) {{ qa_print("state too large\\n"); return 1; }}
    SYST_RVR = 0xFFFFFFu; SYST_CVR = 0u; SYST_CSR = 5u; /* enabled, processor clock, no interrupt */
    uint32_t t0 = SYST_CVR, t1 = SYST_CVR;
    const uint32_t overhead = elapsed(t0, t1);
    t0 = SYST_CVR;
    __asm__ volatile(".rept 1000\\n nop\\n .endr");
    t1 = SYST_CVR;
    const uint32_t nop1000 = elapsed(t0, t1) - overhead;
    uint32_t total_lo = 0, total_hi = 0, worst = 0;
    float diff = 0.0f;
    qa_reset(state_buf);
    for (int k = 0; k < QA_TRACE_STEPS; ++k) {{
        t0 = SYST_CVR;
        qa_step(state_buf, QA_TRACE_OBS[k], action);
        t1 = SYST_CVR;
        const uint32_t d = elapsed(t0, t1) - overhead;
        total_lo += d;
        if (total_lo < d) ++total_hi;
        if (d > worst) worst = d;
        for (int j = 0; j < 3; ++j) {{ /* no libm calls here: the cycle profile counts libm as the policy's */
            float e = action[j] - QA_TRACE_ACTION[k][j];
            e = e < 0.0f ? -e : e;
            diff = e > diff ? e : diff;
        }}
    }}
    put("state_bytes", (uint32_t)qa_state_size());
    put("steps", QA_TRACE_STEPS);
    put("nop1000_ticks", nop1000);
    put("total_ticks_lo", total_lo);
    put("total_ticks_hi", total_hi);
    put("max_ticks", worst);
    put("max_action_diff_e9", (uint32_t)(diff * 1e9f));
    return 0;
}}
"""


def tools() -> dict[str, str | None]:
    """Paths of the cross tools (None where missing)."""
    return {t: shutil.which(t) for t in ("arm-none-eabi-gcc", "arm-none-eabi-size", "qemu-system-arm")}


def missing_tools() -> str | None:
    """Why the Cortex-M4 measurement cannot run here, or None."""
    missing = [t for t, path in tools().items() if path is None]
    if missing:
        return (
            f"{', '.join(missing)} not installed (scripts/setup.sh installs gcc-arm-none-eabi, "
            "libnewlib-arm-none-eabi and qemu-system-arm as root)"
        )
    return None


def _run(cmd: list[str], timeout: float = 600) -> str:
    run = subprocess.run(cmd, capture_output=True, text=True, timeout=timeout)
    if run.returncode != 0:
        raise RuntimeError(f"{' '.join(cmd)} failed ({run.returncode}):\n{run.stderr}{run.stdout}")
    return run.stdout + run.stderr


def write_trace(obs: np.ndarray, actions: np.ndarray, path: Path) -> None:
    """``trace.h``: the observations (steps, 19) and the Python policy's actions (steps, 3) of one episode."""
    obs, actions = np.asarray(obs, np.float32), np.asarray(actions, np.float32)
    text = f"#define QA_TRACE_STEPS {len(obs)}\n"
    text += c_array("QA_TRACE_OBS", obs, per_line=19) + c_array("QA_TRACE_ACTION", actions, per_line=3)
    path.write_text(text)


def arm_build(c_path: Path, out: Path, trace: tuple[np.ndarray, np.ndarray] | None = None) -> dict[str, Path]:
    """Cross-compile ``c_path`` (header beside it) into ``out``: the policy object, its stack-usage file, the
    size image and, with ``trace`` (observations, actions), the trace image."""
    c_path, out = Path(c_path), Path(out)
    out.mkdir(parents=True, exist_ok=True)
    name = c_path.stem
    cc = "arm-none-eabi-gcc"
    inc = ["-I", str(c_path.parent), "-I", str(out)]
    obj = out / f"{name}.arm.o"
    _run([cc, *ARM_FLAGS, "-Wall", "-ffunction-sections", "-fdata-sections", "-fstack-usage", *inc,
          "-c", str(c_path), "-o", str(obj)])  # fmt: skip
    (out / "startup.c").write_text(_STARTUP)
    (out / "an386.ld").write_text(_LINKER)
    link = [*ARM_FLAGS, "-ffunction-sections", "-fdata-sections", "-nostartfiles", "--specs=nano.specs",
            "--specs=nosys.specs", "-Wl,--gc-sections", "-T", str(out / "an386.ld")]  # fmt: skip
    paths = {"object": obj, "stack": obj.with_suffix(".su")}

    def image(main_name: str, main_source: str, elf: Path) -> Path:
        """Link ``startup.c``, the ``main_source`` written as ``main_name`` and the policy's object into ``elf``."""
        (out / main_name).write_text(main_source)
        _run([cc, *link, *inc, str(out / "startup.c"), str(out / main_name), str(obj), "-o", str(elf), "-lm"])
        return elf

    paths["size_image"] = image("size_main.c", _SIZE_MAIN.format(name=name), out / f"{name}_size.elf")
    base = out / "startup_only.elf"
    (out / "empty_main.c").write_text("int main(void) { return 0; }\n")
    _run([cc, *link, str(out / "startup.c"), str(out / "empty_main.c"), "-o", str(base)])
    paths["startup_image"] = base
    if trace is not None:
        write_trace(*trace, out / "trace.h")
        paths["trace_image"] = image("trace_main.c", _TRACE_MAIN.format(name=name), out / f"{name}_trace.elf")
    return paths


def _size(path: Path) -> tuple[int, int, int]:
    """(text, data, bss) bytes of an object or image (``arm-none-eabi-size``, Berkeley format)."""
    line = _run(["arm-none-eabi-size", str(path)]).splitlines()[1].split()
    return int(line[0]), int(line[1]), int(line[2])


def _stack(su: Path) -> int:
    """The deepest call chain's stack [bytes]: the entry point's frame plus the largest callee frame chain
    (``qa_step`` → a block's step → a layer function; conservatively the sum of the frames of the step functions
    and the largest other frame)."""
    frames = {}
    for line in su.read_text().splitlines():
        loc, size, _ = line.split("\t")
        frames[loc.rsplit(":", 1)[-1]] = int(size)
    steps = sum(v for k, v in frames.items() if k == "qa_step" or k.endswith("_step"))
    others = [v for k, v in frames.items() if not (k == "qa_step" or k.endswith("_step"))]
    return steps + (max(others) if others else 0)


@dataclass
class McuReport:
    """Sizes [bytes] and instructions of one policy on the Cortex-M4F."""

    policy: str
    object_flash: int
    """Code and constants of the policy's own object (text + data)."""
    image_flash: int
    """The policy with the libm and C-library code it pulls in: size image minus the startup-only image."""
    ram_static: int
    """Static RAM of the policy (data + bss of its object); the state lives in the caller's memory."""
    state_bytes: int
    stack_bytes: int
    steps: int
    mean_instructions: float
    max_instructions: float
    max_action_diff: float
    """Max |ARM action − Python action| on the trace."""
    cpi: float
    """Estimated cycles per instruction of ``qa_step`` (:func:`cycle_estimate`)."""

    @property
    def ram(self) -> int:
        """State + stack + static RAM."""
        return self.ram_static + self.state_bytes + self.stack_bytes

    def cycles(self, which: str = "mean") -> float:
        return (self.mean_instructions if which == "mean" else self.max_instructions) * self.cpi

    def us_at_clock(self, which: str = "mean") -> float:
        return self.cycles(which) / CLOCK_HZ * 1e6


def measure(
    name: str, c_path: Path, out: Path, trace: tuple[np.ndarray, np.ndarray], cycles: bool = True
) -> McuReport:
    """Build (:func:`arm_build`), size and run the trace under QEMU; the :class:`McuReport` (``cpi`` from
    :func:`cycle_estimate`, or NaN without ``cycles``)."""
    paths = arm_build(c_path, out, trace)
    cpi = cycle_estimate(c_path, out / "profile", trace)["cpi"] if cycles else float("nan")
    text, data, bss = _size(paths["object"])
    img, base = _size(paths["size_image"]), _size(paths["startup_image"])
    cmd = ["qemu-system-arm", "-M", QEMU_MACHINE, "-cpu", "cortex-m4", "-icount", f"shift={ICOUNT_SHIFT}",
           "-nographic", "-monitor", "none", "-serial", "none", "-semihosting-config", "enable=on,target=native",
           "-kernel", str(paths["trace_image"])]  # fmt: skip
    output = _run(cmd, timeout=900)
    vals = {k: int(v) for k, v in re.findall(r"^(\w+) (\d+)$", output, flags=re.M)}
    if "max_ticks" not in vals:
        raise RuntimeError(f"no measurement in the QEMU output:\n{output}")
    per_insn = vals["nop1000_ticks"] / 1000.0
    total = vals["total_ticks_lo"] + (vals["total_ticks_hi"] << 32)
    return McuReport(
        policy=name,
        object_flash=text + data,
        image_flash=(img[0] + img[1]) - (base[0] + base[1]),
        ram_static=data + bss,
        state_bytes=vals["state_bytes"],
        stack_bytes=_stack(paths["stack"]),
        steps=vals["steps"],
        mean_instructions=total / vals["steps"] / per_insn,
        max_instructions=vals["max_ticks"] / per_insn,
        max_action_diff=vals["max_action_diff_e9"] * 1e-9,
        cpi=cpi,
    )


# ---- cycle estimate ---------------------------------------------------------------------------------------------

_FP_MAC = ("vmla", "vmls", "vnmla", "vnmls", "vfma", "vfms", "vfnma", "vfnms")
_BRANCHES = ("b", "bl", "bx", "blx", "cbz", "cbnz")
HARNESS = ("main", "reset_handler", "put", "qa_print", "qa_exit", "halt", "semihost", "elapsed", "strlen")
"""Functions of the trace image that are not the policy (their instructions are not counted)."""


def _n_regs(operands: str) -> int:
    """Registers in a ``{...}`` list (ranges like s16-s31 counted)."""
    inside = operands[operands.find("{") + 1 : operands.find("}")]
    n = 0
    for part in inside.split(","):
        part = part.strip()
        if "-" in part:
            lo, hi = part.split("-")
            n += int(hi.strip()[1:]) - int(lo.strip()[1:]) + 1
        elif part:
            n += 1
    return n


def instruction_cycles(mnemonic: str, operands: str, taken: bool, after_load: bool = False) -> int:
    """Cycles of one executed instruction under the Cortex-M4 TRM's timings, zero-wait-state memory: ALU and
    single-precision add/mul 1, loads and stores 2 (1 right after another single load or store: the pipelined
    case), LDM/STM/PUSH/POP/VLDM/VSTM/VPUSH/VPOP 1 + N, VFMA-class 3, VDIV/VSQRT 14, integer divide 7 (2-12),
    MLA/MLS 2, a taken branch 3 (1 + a 2-cycle refill), untaken 1."""
    if is_single_load_store(mnemonic):
        return 1 if after_load else 2
    base = mnemonic.split(".")[0]
    core = base[:-2] if len(base) > 3 and base[-2:] in _COND else base
    if core.startswith("v"):
        if core in ("vldm", "vldmia", "vstm", "vstmia", "vstmdb", "vpush", "vpop"):
            return 1 + _n_regs(operands)
        if core in _FP_MAC:
            return 3
        return 14 if core in ("vdiv", "vsqrt") else 1
    if core in ("ldm", "ldmia", "stm", "stmia", "stmdb", "push", "pop"):
        return 1 + _n_regs(operands) + (2 if "pc" in operands and core in ("pop", "ldm", "ldmia") else 0)
    if core in ("ldrd", "strd"):
        return 3
    if core in ("sdiv", "udiv"):
        return 7
    if core in ("mla", "mls"):
        return 2
    if core in _BRANCHES or base in _BRANCHES or (core == "b" or base.startswith("b") and base[1:3] in _COND):
        return 3 if taken else 1
    return 1


def is_single_load_store(mnemonic: str) -> bool:
    """LDR/STR (any width, not doubleword) and VLDR/VSTR."""
    base = mnemonic.split(".")[0]
    return base.startswith(("ldr", "str", "vldr", "vstr")) and not base.startswith(("ldrd", "strd"))


_COND = ("eq", "ne", "cs", "cc", "hs", "lo", "mi", "pl", "vs", "vc", "hi", "ls", "ge", "lt", "gt", "le")


def _disassembly(image: Path) -> dict[int, tuple[str, str, str, int]]:
    """Address → (function, mnemonic, operands, size in bytes) of every instruction of ``image``."""
    table, func = {}, ""
    for line in _run(["arm-none-eabi-objdump", "-d", str(image)]).splitlines():
        head = re.match(r"^([0-9a-f]+) <(.+)>:$", line)
        if head:
            func = head.group(2)
            continue
        m = re.match(r"^\s+([0-9a-f]+):\t([0-9a-f ]+)\t(\S+)\s*(.*)$", line)
        if m:
            size = len(m.group(2).replace(" ", "")) // 2
            table[int(m.group(1), 16)] = (func, m.group(3), m.group(4), size)
    return table


def cycle_estimate(c_path: Path, out: Path, trace: tuple[np.ndarray, np.ndarray], steps: int = 3) -> dict[str, float]:
    """Estimated Cortex-M4 cycles per ``qa_step``: QEMU runs ``steps`` steps one instruction per block with its
    execution log on; every executed policy instruction is weighted by :func:`instruction_cycles`. Returns the
    instructions and cycles per step (means over the steps after the first) and the resulting CPI."""
    obs, act = trace
    paths = arm_build(c_path, out, (obs[:steps], act[:steps]))
    log = out / "exec.log"
    cmd = ["qemu-system-arm", "-M", QEMU_MACHINE, "-cpu", "cortex-m4", "-nographic", "-monitor", "none",
           "-serial", "none", "-semihosting-config", "enable=on,target=native", "-singlestep", "-d", "exec,nochain",
           "-D", str(log), "-kernel", str(paths["trace_image"])]  # fmt: skip
    _run(cmd, timeout=900)
    table = _disassembly(paths["trace_image"])
    entry = next(a for a, (f, *_rest) in table.items() if f == "qa_step")
    pcs = [int(m, 16) for m in re.findall(r"^Trace \d+: \S+ \[[0-9a-f]+/([0-9a-f]+)/", log.read_text(), flags=re.M)]
    log.unlink()
    starts = [i for i, pc in enumerate(pcs) if pc == entry]
    per_step = []
    for k in range(1, len(starts) - 1 if len(starts) > 2 else len(starts)):
        end = starts[k + 1] if k + 1 < len(starts) else len(pcs)
        insns = cycles = 0
        after_load = False
        for i in range(starts[k], end):
            func, mnemonic, operands, size = table.get(pcs[i], ("?", "", "", 2))
            if func in HARNESS:
                after_load = False
                continue
            taken = i + 1 < len(pcs) and pcs[i + 1] != pcs[i] + size
            insns += 1
            cycles += instruction_cycles(mnemonic, operands, taken, after_load)
            after_load = is_single_load_store(mnemonic)
        per_step.append((insns, cycles))
    insns, cycles = (float(np.mean([p[j] for p in per_step])) for j in (0, 1))
    return {"instructions": insns, "cycles": cycles, "cpi": cycles / insns}
