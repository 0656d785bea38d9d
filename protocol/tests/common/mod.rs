//! A minimal `embedded_can::Frame` for the tests: the protocol must work with any frame type.
#![allow(dead_code)]
use embedded_can::{Frame, Id};

#[derive(Debug, Clone, PartialEq)]
pub struct TestFrame {
    pub id: Id,
    pub remote: bool,
    pub dlc: usize,
    pub data: [u8; 8],
}

impl Frame for TestFrame {
    fn new(id: impl Into<Id>, data: &[u8]) -> Option<Self> {
        if data.len() > 8 {
            return None;
        }
        let mut d = [0; 8];
        d[..data.len()].copy_from_slice(data);
        Some(Self {
            id: id.into(),
            remote: false,
            dlc: data.len(),
            data: d,
        })
    }
    fn new_remote(id: impl Into<Id>, dlc: usize) -> Option<Self> {
        (dlc <= 8).then(|| Self {
            id: id.into(),
            remote: true,
            dlc,
            data: [0; 8],
        })
    }
    fn is_extended(&self) -> bool {
        matches!(self.id, Id::Extended(_))
    }
    fn is_remote_frame(&self) -> bool {
        self.remote
    }
    fn id(&self) -> Id {
        self.id
    }
    fn dlc(&self) -> usize {
        self.dlc
    }
    fn data(&self) -> &[u8] {
        if self.remote {
            &[]
        } else {
            &self.data[..self.dlc]
        }
    }
}

/// Parses "030#0011..." (candump's compact form) into id and bytes.
pub fn hex_frame(s: &str) -> (u16, Vec<u8>) {
    let (id, data) = s.split_once('#').unwrap();
    let bytes = (0..data.len())
        .step_by(2)
        .map(|i| u8::from_str_radix(&data[i..i + 2], 16).unwrap())
        .collect();
    (u16::from_str_radix(id, 16).unwrap(), bytes)
}
