//! Our candump parser against socketcan's `dump` parser (an independent implementation):
//! both read the same lines to the same frames and time stamps.
#![cfg(target_os = "linux")]
use bus::candump::{format_record, Reader};
use bus::CanFrame;
use embedded_can::Frame;
use std::time::Duration;

#[test]
fn both_parsers_agree() {
    let frames = [
        CanFrame::standard(0x010, &[1, 2, 3, 4, 5, 6, 7, 8]).unwrap(),
        CanFrame::standard(0x7FF, &[]).unwrap(),
        CanFrame::standard(0x031, &[0xAB; 5]).unwrap(),
        CanFrame::extended(0x18DA_F110, &[0x02, 0x10, 0x03]).unwrap(),
    ];
    let mut log = String::new();
    for (i, f) in frames.iter().enumerate() {
        log.push_str(&format_record(
            Duration::new(1_700_000_000 + i as u64, 123_456_000 * i as u32),
            "vcan0",
            f,
        ));
        log.push('\n');
    }
    let ours: Vec<_> = Reader::new(log.as_bytes()).map(|r| r.unwrap()).collect();
    let mut theirs = socketcan::dump::Reader::from_reader(log.as_bytes());
    for (o, f) in ours.iter().zip(frames.iter()) {
        let t = theirs.next_record().unwrap().unwrap();
        assert_eq!(o.time.as_micros() as u64, t.t_us);
        assert_eq!(o.interface, t.device);
        assert_eq!(o.frame, *f);
        let socketcan::CanAnyFrame::Normal(tf) = t.frame else {
            panic!("not a data frame")
        };
        assert_eq!(tf.data(), f.data());
        assert_eq!(embedded_can::Frame::id(&tf), f.id());
    }
    assert!(theirs.next_record().unwrap().is_none());
}
