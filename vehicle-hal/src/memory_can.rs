//! An in-memory CAN bus behind the `embedded_can` traits.
//!
//! This machine's kernel (and CI's) has no SocketCAN, so every CAN path is tested on this bus:
//! [`MemoryCanPort`] implements `embedded_can::nb::Can` exactly as `socketcan::CanSocket` does,
//! and the code under test cannot tell them apart. Every frame a port transmits is delivered to
//! every other port (a broadcast bus, no acceptance filters); each port has a bounded receive
//! queue whose overrun is reported once, like a controller's RX overrun flag.

use std::collections::VecDeque;
use std::sync::{Arc, Mutex, MutexGuard, PoisonError};

use embedded_can::{Frame, Id};

/// A classic CAN frame (up to 8 data bytes).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub struct MemoryFrame {
    id: Id,
    data: [u8; 8],
    dlc: u8,
    remote: bool,
}

impl Frame for MemoryFrame {
    fn new(id: impl Into<Id>, data: &[u8]) -> Option<Self> {
        if data.len() > 8 {
            return None;
        }
        let mut buf = [0u8; 8];
        buf[..data.len()].copy_from_slice(data);
        Some(Self {
            id: id.into(),
            data: buf,
            dlc: data.len() as u8,
            remote: false,
        })
    }

    fn new_remote(id: impl Into<Id>, dlc: usize) -> Option<Self> {
        if dlc > 8 {
            return None;
        }
        Some(Self {
            id: id.into(),
            data: [0; 8],
            dlc: dlc as u8,
            remote: true,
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
        self.dlc.into()
    }

    fn data(&self) -> &[u8] {
        if self.remote {
            &[]
        } else {
            &self.data[..usize::from(self.dlc)]
        }
    }
}

/// Errors of the in-memory bus.
#[derive(Debug, Clone, Copy, PartialEq, Eq, thiserror::Error)]
#[non_exhaustive]
pub enum MemoryCanError {
    /// The bus is off (set by [`MemoryCanBus::set_bus_off`]); nothing can be sent.
    #[error("CAN bus off")]
    BusOff,
    /// Frames were lost because this port's receive queue was full.
    #[error("receive queue overrun: {lost} frames lost")]
    Overrun {
        /// Frames lost since the last report.
        lost: u64,
    },
}

impl embedded_can::Error for MemoryCanError {
    fn kind(&self) -> embedded_can::ErrorKind {
        match self {
            MemoryCanError::BusOff => embedded_can::ErrorKind::Other,
            MemoryCanError::Overrun { .. } => embedded_can::ErrorKind::Overrun,
        }
    }
}

#[derive(Debug)]
struct Node {
    queue: VecDeque<MemoryFrame>,
    lost: u64,
}

#[derive(Debug)]
struct Bus {
    nodes: Vec<Node>,
    capacity: usize,
    bus_off: bool,
    delivered: u64,
}

/// The bus; create one, then a [`MemoryCanPort`] per node.
#[derive(Debug, Clone)]
pub struct MemoryCanBus {
    bus: Arc<Mutex<Bus>>,
}

fn lock(bus: &Mutex<Bus>) -> MutexGuard<'_, Bus> {
    // A panic while holding the lock cannot leave the queues inconsistent (every mutation is a
    // single push or pop), so a poisoned lock is still usable.
    bus.lock().unwrap_or_else(PoisonError::into_inner)
}

impl MemoryCanBus {
    /// A bus whose ports each buffer up to `capacity` received frames.
    pub fn new(capacity: usize) -> Self {
        Self {
            bus: Arc::new(Mutex::new(Bus {
                nodes: Vec::new(),
                capacity: capacity.max(1),
                bus_off: false,
                delivered: 0,
            })),
        }
    }

    /// Attaches a new node.
    pub fn port(&self) -> MemoryCanPort {
        let mut bus = lock(&self.bus);
        let capacity = bus.capacity;
        bus.nodes.push(Node {
            queue: VecDeque::with_capacity(capacity),
            lost: 0,
        });
        MemoryCanPort {
            bus: Arc::clone(&self.bus),
            node: bus.nodes.len() - 1,
        }
    }

    /// Simulates a bus-off condition (transmissions fail) or recovery from it.
    pub fn set_bus_off(&self, off: bool) {
        lock(&self.bus).bus_off = off;
    }

    /// Frames transmitted so far.
    pub fn frames_transmitted(&self) -> u64 {
        lock(&self.bus).delivered
    }
}

impl Default for MemoryCanBus {
    fn default() -> Self {
        Self::new(256)
    }
}

/// One node on a [`MemoryCanBus`].
#[derive(Debug)]
pub struct MemoryCanPort {
    bus: Arc<Mutex<Bus>>,
    node: usize,
}

impl embedded_can::nb::Can for MemoryCanPort {
    type Frame = MemoryFrame;
    type Error = MemoryCanError;

    fn transmit(&mut self, frame: &MemoryFrame) -> nb::Result<Option<MemoryFrame>, MemoryCanError> {
        let mut bus = lock(&self.bus);
        if bus.bus_off {
            return Err(nb::Error::Other(MemoryCanError::BusOff));
        }
        let capacity = bus.capacity;
        for (i, node) in bus.nodes.iter_mut().enumerate() {
            if i == self.node {
                continue;
            }
            if node.queue.len() >= capacity {
                node.lost += 1;
            } else {
                node.queue.push_back(*frame);
            }
        }
        bus.delivered += 1;
        Ok(None)
    }

    fn receive(&mut self) -> nb::Result<MemoryFrame, MemoryCanError> {
        let mut bus = lock(&self.bus);
        let Some(node) = bus.nodes.get_mut(self.node) else {
            return Err(nb::Error::WouldBlock);
        };
        if node.lost > 0 {
            let lost = std::mem::take(&mut node.lost);
            return Err(nb::Error::Other(MemoryCanError::Overrun { lost }));
        }
        node.queue.pop_front().ok_or(nb::Error::WouldBlock)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use embedded_can::StandardId;
    use embedded_can::nb::Can;

    fn frame(id: u16, data: &[u8]) -> MemoryFrame {
        MemoryFrame::new(StandardId::new(id).unwrap(), data).unwrap()
    }

    #[test]
    fn broadcasts_to_the_other_nodes_only() {
        let bus = MemoryCanBus::new(4);
        let mut a = bus.port();
        let mut b = bus.port();
        let mut c = bus.port();
        a.transmit(&frame(0x10, &[1, 2])).unwrap();
        assert_eq!(b.receive().unwrap().data(), &[1, 2]);
        assert_eq!(
            c.receive().unwrap().id(),
            Id::Standard(StandardId::new(0x10).unwrap())
        );
        assert!(matches!(a.receive(), Err(nb::Error::WouldBlock)));
        assert!(MemoryFrame::new(StandardId::ZERO, &[0; 9]).is_none());
    }

    #[test]
    fn overrun_and_bus_off_are_reported() {
        let bus = MemoryCanBus::new(2);
        let mut a = bus.port();
        let mut b = bus.port();
        for i in 0..5 {
            a.transmit(&frame(0x10, &[i])).unwrap();
        }
        assert!(matches!(
            b.receive(),
            Err(nb::Error::Other(MemoryCanError::Overrun { lost: 3 }))
        ));
        assert_eq!(b.receive().unwrap().data(), &[0]);
        bus.set_bus_off(true);
        assert!(matches!(
            a.transmit(&frame(1, &[])),
            Err(nb::Error::Other(MemoryCanError::BusOff))
        ));
    }
}
