//! `protocol::csp::Reassembler` (CFP v1 and v2 reassembly) over an arbitrary
//! sequence of frames, mixed with whole packets from `Transmitter`.
//!
//! Input: `[ctl0]` then 14-byte records `[ctl, id0..id3, dt, d0..d7]`.
//! `ctl0` bit 0: CSP version (0: v1, 1: v2); bits 1-2: pool size - 1 (1..=4 buffers).
//! Record `ctl` bits 0-3: DLC (9..15 give 9 bytes: not a CAN frame); bit 4: squeeze the id
//! into one key so frames collide with each other (v1: src 1, dst 2, only type, remain and a
//! 2-bit identifier vary; v2: prio 2, dst 2, sender 1, only the low 7 bits vary); bit 5: the
//! record is instead a whole packet: payload length `d0 | (d1 & 1) << 8` (at most 256, of
//! the pattern `i * 7 + 3`), src `d2`, dst `d3`, ports `d4`, `d5`, sent through a
//! `Transmitter` and fed in frame by frame. `dt` advances the clock by `dt * 8` ms.
//!
//! Properties: never panics; never more packets in progress than buffers; every rejection is
//! counted in exactly one counter, by one; a delivered packet has at most 256 bytes; and a whole
//! packet fed in order is always delivered intact (its broadcast address aside, which the
//! receiver rewrites), even when every buffer was busy (the least recently used one is reused).
#![no_main]
use libfuzzer_sys::fuzz_target;
use protocol::csp::{
    Counters, CspId, Packet, Reassembler, RxReject, Transmit, Transmitter, Version, MTU,
};

fn counted(version: Version, before: &Counters, after: &Counters, r: RxReject) {
    let d = |a: u32, b: u32| a - b;
    let (f, e, n) = (
        d(after.frame, before.frame),
        d(after.rx_error, before.rx_error),
        d(after.not_cfp, before.not_cfp),
    );
    let want = match r {
        RxReject::NoBuffer | RxReject::ShortBegin | RxReject::FrameLost => (1, 0, 0),
        RxReject::LengthTooLarge(_) => (0, 1, 0),
        // libcsp counts it in `frame` for v1, in `rx_error` for v2.
        RxReject::Overflow if version == Version::V1 => (1, 0, 0),
        RxReject::Overflow => (0, 1, 0),
        RxReject::NotCfp => (0, 0, 1),
    };
    assert_eq!((f, e, n), want, "{r:?} counted as {:?}", (f, e, n));
    assert_eq!(after.delivered, before.delivered);
}

fn run<const N: usize>(version: Version, records: &[u8]) {
    let mut rx = Reassembler::<N>::new(version, 7);
    let mut tx = Transmitter::new(version, 9);
    let mut now: u32 = 0;
    let max = version.max_address();
    for rec in records.chunks_exact(14) {
        let ctl = rec[0];
        let raw = u32::from_le_bytes([rec[1], rec[2], rec[3], rec[4]]);
        now = now.wrapping_add(u32::from(rec[5]) * 8);
        let d = &rec[6..14];
        if ctl & 0x20 != 0 {
            let len = (usize::from(d[0]) | usize::from(d[1] & 1) << 8).min(MTU);
            let payload: Vec<u8> = (0..len).map(|i| (i * 7 + 3) as u8).collect();
            let id = CspId {
                prio: d[4] >> 6,
                src: u16::from(d[2]) % (max + 1),
                // Never the transmitter's own address (that would be a loopback).
                dst: match u16::from(d[3]) % (max + 1) {
                    9 => 10,
                    a => a,
                },
                dport: d[4] & 0x3F,
                sport: d[5] & 0x3F,
                flags: d[5] >> 6,
            };
            let packet = Packet::new(id, &payload).unwrap();
            let Ok(Transmit::Frames(frames)) = tx.send(&packet, None) else {
                panic!("a valid packet was not sent: {id:?}");
            };
            let mut got = None;
            for f in frames {
                let before = *rx.counters();
                match rx.receive(now, f.id, f.data()) {
                    Ok(Some(p)) => got = Some(*p),
                    Ok(None) => {}
                    Err(r) => panic!("in-order frame {f:?} of {id:?} rejected: {r:?} ({before:?})"),
                }
            }
            let mut want = packet;
            if want.id.dst == max {
                want.id.dst = 7;
            }
            assert_eq!(got, Some(want), "whole packet not delivered intact");
        } else {
            let len = usize::from(ctl & 0x0F).min(9);
            let mut data = [0u8; 9];
            data[..8].copy_from_slice(d);
            let id = match (ctl & 0x10 != 0, version) {
                (false, _) => raw & 0x3FFF_FFFF, // sometimes above 29 bits
                (true, Version::V1) => 0x0110_0000 | (raw & 0x0007_FC00) | (raw & 0x3),
                (true, Version::V2) => 0x1000_4080 | (raw & 0x7F),
            };
            let before = *rx.counters();
            let full = rx.pending() == N;
            let r = rx
                .receive(now, id, &data[..len])
                .map(|p| p.map(|p| p.len()));
            let after = *rx.counters();
            // At most one eviction per frame, and only from a full pool.
            let evicted = after.evicted - before.evicted;
            assert!(
                evicted <= u32::from(full),
                "{evicted} evictions, pool full: {full}"
            );
            let unevicted = Counters {
                evicted: before.evicted,
                last_errno: before.last_errno,
                ..after
            };
            match r {
                Ok(Some(len)) => {
                    assert!(len <= MTU);
                    assert_eq!(
                        unevicted,
                        Counters {
                            delivered: before.delivered + 1,
                            ..before
                        }
                    );
                }
                Ok(None) => assert_eq!(unevicted, before),
                Err(r) => counted(version, &before, &after, r),
            }
        }
        assert!(rx.pending() <= N, "{} buffers in use of {N}", rx.pending());
    }
}

fuzz_target!(|input: &[u8]| {
    let Some((&ctl0, records)) = input.split_first() else {
        return;
    };
    let version = if ctl0 & 1 == 0 {
        Version::V1
    } else {
        Version::V2
    };
    match (ctl0 >> 1) & 0x3 {
        0 => run::<1>(version, records),
        1 => run::<2>(version, records),
        2 => run::<3>(version, records),
        _ => run::<4>(version, records),
    }
});
