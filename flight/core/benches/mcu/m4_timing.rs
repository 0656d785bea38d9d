//! Cortex-M4 cycle model from an executed-instruction trace (host side of the MCU benches).
//!
//! [`profile`] reads QEMU's `-d in_asm,exec,nochain` log (a file or a FIFO) of a run whose
//! guest calls two marker functions (`bx lr`) around the regions of interest, counts the
//! executed instructions between the markers per class and the taken/not-taken branches, and
//! turns the mix into a CPI range with the ARM Cortex-M4 TRM cycle counts (low: pipeline refill
//! P = 1, pipelined neighbouring loads/stores, IT folded; high: P = 3, no pipelining, IT 1
//! cycle). It assumes 0-wait-state memory (code in SRAM, or flash with all accelerator hits).
//! The last line it prints is `CPI <low> <high> <instructions per region>`.

/// Instruction classes of the Cortex-M4 cycle model (ARM Cortex-M4 TRM, instruction timing).
#[derive(Clone, Copy, PartialEq, Eq, Debug)]
enum Class {
    /// Data processing, moves, shifts, bit fields, compares, multiplies (1 cycle on M4).
    Alu,
    /// IT (folded: 0-1 cycles).
    It,
    /// Single load or store (2 cycles, 1 when it follows another one: pipelined).
    LoadStore,
    /// LDRD / STRD (3).
    LoadStoreDual,
    /// LDM / STM / PUSH / POP with N registers (1 + N; + P if it pops pc).
    Multiple(u8, bool),
    /// VLDR / VSTR / VLDM / VSTM / VPUSH / VPOP with N words (1 + N).
    FpMemory(u8),
    /// VMOV between two core registers and a double register (2) or a single one (1).
    FpMove(u8),
    /// UDIV / SDIV (2-12).
    Divide,
    /// VDIV / VSQRT (14: single precision; the f64 code has none, its f64 is software).
    FpDivSqrt,
    /// B, BL, BX, BLX, CBZ, TBB... (1 not taken, 1 + P taken; P = 1-3 refill).
    Branch,
}

impl Class {
    const NAMES: [&'static str; 10] = [
        "ALU/mul/shift/compare (1)",
        "IT (0-1)",
        "LDR/STR single (1-2)",
        "LDRD/STRD (3)",
        "LDM/STM/PUSH/POP (1+N)",
        "VLDR/VSTR/VPUSH/VPOP (1+N)",
        "VMOV core<->FPU (1-2)",
        "UDIV/SDIV (2-12)",
        "branches (1 or 1+P)",
        "VDIV/VSQRT (14)",
    ];
    fn index(self) -> usize {
        match self {
            Class::Alu => 0,
            Class::It => 1,
            Class::LoadStore => 2,
            Class::LoadStoreDual => 3,
            Class::Multiple(..) => 4,
            Class::FpMemory(_) => 5,
            Class::FpMove(_) => 6,
            Class::Divide => 7,
            Class::Branch => 8,
            Class::FpDivSqrt => 9,
        }
    }
}

/// Words moved by a register list such as `{r4, r5, r7, lr}` or `{d8, d9}` or `{d8-d15}`.
fn reg_words(ops: &str) -> (u8, bool) {
    let list = ops
        .split_once('{')
        .and_then(|(_, r)| r.split_once('}'))
        .map_or("", |(l, _)| l);
    let (mut words, mut pc) = (0u32, false);
    for item in list.split(',').map(str::trim).filter(|x| !x.is_empty()) {
        let per = if item.starts_with('d') { 2 } else { 1 };
        let n = match item.split_once('-') {
            Some((a, b)) => {
                let num = |x: &str| x.trim()[1..].parse::<u32>().unwrap_or(0);
                num(b).saturating_sub(num(a)) + 1
            }
            None => 1,
        };
        pc |= item == "pc";
        words += per * n;
    }
    (words.min(255) as u8, pc)
}

fn classify(mnemonic: &str, ops: &str) -> Class {
    const COND: [&str; 16] = [
        "eq", "ne", "cs", "hs", "cc", "lo", "mi", "pl", "vs", "vc", "hi", "ls", "ge", "lt", "gt",
        "le",
    ];
    let m = mnemonic.split('.').next().unwrap_or(mnemonic);
    // Drop an IT condition suffix (movlo, poplo, vldrle, bxeq...).
    let base = COND
        .iter()
        .find_map(|c| m.strip_suffix(c).filter(|b| b.len() >= 2 || *b == "b"))
        .unwrap_or(m);
    let is = |names: &[&str]| names.contains(&base) || names.contains(&m);
    if m.starts_with("it") {
        Class::It
    } else if is(&["b", "bl", "bx", "blx", "cbz", "cbnz", "tbb", "tbh"]) {
        Class::Branch
    } else if is(&[
        "push", "pop", "ldm", "stm", "ldmia", "stmia", "ldmdb", "stmdb",
    ]) {
        let (n, pc) = reg_words(ops);
        Class::Multiple(n, pc)
    } else if is(&[
        "vpush", "vpop", "vldmia", "vstmia", "vldmdb", "vstmdb", "vldm", "vstm",
    ]) {
        Class::FpMemory(reg_words(ops).0)
    } else if is(&["vldr", "vstr"]) {
        Class::FpMemory(if ops.trim_start().starts_with('d') {
            2
        } else {
            1
        })
    } else if is(&["vmov"]) {
        let cores = ops.split(',').filter(|o| o.trim().starts_with('r')).count();
        Class::FpMove(if cores >= 2 { 2 } else { 1 })
    } else if is(&["ldrd", "strd"]) {
        Class::LoadStoreDual
    } else if base.starts_with("ldr") || base.starts_with("str") {
        Class::LoadStore
    } else if is(&["udiv", "sdiv"]) {
        Class::Divide
    } else if is(&["vdiv", "vsqrt"]) {
        Class::FpDivSqrt
    } else {
        Class::Alu
    }
}

/// Reads QEMU's `-d in_asm,exec,nochain` log (a file or a FIFO) of a `profile` run and counts,
/// between the markers, the instructions per class and the cycles of the low and high model;
/// `what` names the marked regions in the report.
// Long: one pass over QEMU's instruction trace, classifying each instruction for the timing
// model.
pub fn profile(path: &str, begin: u32, end: u32, what: &str) -> Result<(), String> {
    use std::collections::HashMap;
    use std::io::BufRead;
    struct Tb {
        insns: Vec<(u32, u8, Class)>,
    }
    let f = std::fs::File::open(path).map_err(|e| format!("{path}: {e}"))?;
    let mut tbs: HashMap<u32, Tb> = HashMap::new();
    let mut cur: Option<Tb> = None;
    let mut counts = [0u64; 10];
    let (mut lo, mut hi) = (0u64, 0u64);
    let (mut taken, mut not_taken) = (0u64, 0u64);
    let mut inside = false;
    let mut regions = 0u32;
    // Last instruction of the previous counted TB, if a branch: (address, size).
    let mut pending: Option<(u32, u8)> = None;
    for line in std::io::BufReader::new(f).lines() {
        let line = line.map_err(|e| e.to_string())?;
        if line.starts_with("IN:") {
            cur = Some(Tb { insns: Vec::new() });
        } else if let (Some(tb), Some(rest)) = (cur.as_mut(), line.strip_prefix("0x")) {
            let mut it = rest.split_whitespace();
            let addr = it
                .next()
                .and_then(|a| u32::from_str_radix(a.trim_end_matches(':'), 16).ok());
            let h1 = it.next().and_then(|h| u16::from_str_radix(h, 16).ok());
            let (Some(addr), Some(h1)) = (addr, h1) else {
                continue;
            };
            let wide = h1 >> 11 >= 0b11101;
            if wide {
                it.next();
            }
            let mnemonic = it.next().unwrap_or("");
            let ops: String = it.collect::<Vec<_>>().join(" ");
            tb.insns
                .push((addr, if wide { 4 } else { 2 }, classify(mnemonic, &ops)));
        } else if let Some(rest) = line.strip_prefix("Trace ") {
            if let Some(tb) = cur.take() {
                if let Some(first) = tb.insns.first() {
                    tbs.insert(first.0, tb);
                }
            }
            let pc = rest
                .split_once('[')
                .and_then(|(_, r)| r.split('/').nth(1))
                .and_then(|p| u32::from_str_radix(p, 16).ok())
                .ok_or_else(|| format!("unexpected exec line: {line}"))?;
            if let Some((a, s)) = pending.take() {
                if pc == a + s as u32 {
                    not_taken += 1;
                    lo += 1;
                    hi += 1;
                } else {
                    taken += 1;
                    lo += 2;
                    hi += 4;
                }
            }
            if pc == begin {
                inside = true;
                regions += 1;
                continue;
            }
            if pc == end {
                inside = false;
                continue;
            }
            if !inside {
                continue;
            }
            let tb = tbs
                .get(&pc)
                .ok_or_else(|| format!("no translation seen for pc {pc:#x}"))?;
            let mut prev_single = false;
            let n = tb.insns.len();
            for (i, &(addr, size, class)) in tb.insns.iter().enumerate() {
                counts[class.index()] += 1;
                let (l, h) = match class {
                    Class::Alu => (1, 1),
                    Class::It => (0, 1),
                    Class::LoadStore => (if prev_single { 1 } else { 2 }, 2),
                    Class::LoadStoreDual => (3, 3),
                    Class::Multiple(r, pops_pc) => {
                        let b = 1 + r as u64;
                        if pops_pc {
                            (b + 1, b + 3)
                        } else {
                            (b, b)
                        }
                    }
                    Class::FpMemory(w) => (1 + w as u64, 1 + w as u64),
                    Class::FpMove(c) => (c as u64, c as u64),
                    Class::Divide => (2, 12),
                    Class::FpDivSqrt => (14, 14),
                    Class::Branch => {
                        if i + 1 == n {
                            // Taken or not is known from the next TB.
                            pending = Some((addr, size));
                            (0, 0)
                        } else {
                            (2, 4)
                        }
                    }
                };
                lo += l;
                hi += h;
                prev_single = class == Class::LoadStore;
            }
        }
    }
    let total: u64 = counts.iter().sum();
    if total == 0 || regions == 0 {
        return Err("no instructions between the profile markers (wrong log?)".into());
    }
    println!(
        "instruction mix of {} {what} ({total} instructions, {:.0} per update):",
        regions,
        total as f64 / regions as f64
    );
    for (name, c) in Class::NAMES.iter().zip(counts) {
        println!("  {name:<28} {:>6.2} %", c as f64 * 100.0 / total as f64);
    }
    println!(
        "  branches taken {:.1} % of {}",
        taken as f64 * 100.0 / (taken + not_taken).max(1) as f64,
        taken + not_taken
    );
    let (cpi_lo, cpi_hi) = (lo as f64 / total as f64, hi as f64 / total as f64);
    println!(
        "cycle model: low (P = 1, pipelined loads, IT folded, DIV 2) CPI {cpi_lo:.3}; \
         high (P = 3, no load pipelining, IT 1, DIV 12) CPI {cpi_hi:.3}; 0-wait-state memory"
    );
    println!(
        "CPI {cpi_lo:.4} {cpi_hi:.4} {:.1}",
        total as f64 / regions as f64
    );
    Ok(())
}
