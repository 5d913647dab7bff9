//! An emulator of N Dynamixel X-series servos on one end of a serial port (normally the
//! other end of `serial2::SerialPort::pair()`), for tests and benches.
//!
//! It parses instruction packets with this crate's codec, keeps an X-series control table
//! per servo, answers ping / read / write / sync read (in id order) at once, applies sync
//! writes, enforces the EEPROM-needs-torque-off rule, runs the Bus_Watchdog, and follows goals
//! instantly (present position = goal while torque is on in position mode). Each servo can be
//! told to misbehave: never answer, report a wrong model number, raise a hardware error, or
//! send replies with a corrupt CRC.

use std::collections::BTreeMap;
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::{Arc, Mutex, MutexGuard};
use std::thread::JoinHandle;
use std::time::{Duration, Instant};

use serial2::SerialPort;

use super::codec::{
    self, BROADCAST_ID, DecodeStep, RawPacket, instruction, parse_read_params,
    parse_sync_read_params, parse_sync_write_params, parse_write_params, status_error,
};
use super::control_table::x_series;

/// How a servo misbehaves.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Misbehaviour {
    /// Never answers (as if unplugged from the daisy chain).
    Silent,
    /// Reports this Model_Number.
    WrongModel(u16),
    /// Sets Hardware_Error_Status to these bits: alert bit in every status, torque drops.
    HardwareError(u8),
    /// Every status packet it sends has a corrupt CRC.
    CorruptCrc,
    /// Every status packet it sends has a length field of 1 (below the minimum of 4): line
    /// noise that a careless parser underflows on.
    ShortLength,
    /// Drops its next `n` status packets, then behaves (a lost reply on a noisy bus).
    DropReplies(u32),
}

/// Counters of what the emulator received.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct EmulatorCounters {
    /// Well-formed instruction packets.
    pub instructions: u64,
    pub sync_writes: u64,
    pub sync_reads: u64,
    /// Instruction packets that failed their CRC (ignored, as a servo does).
    pub crc_errors: u64,
    /// Status packets sent.
    pub replies: u64,
}

#[derive(Debug)]
struct Servo {
    table: [u8; x_series::TABLE_END as usize],
    misbehaviour: Option<Misbehaviour>,
    last_packet: Instant,
    goal_writes: Vec<i32>,
}

impl Servo {
    fn new(id: u8, model: u16) -> Self {
        let mut table = [0u8; x_series::TABLE_END as usize];
        table[0..2].copy_from_slice(&model.to_le_bytes());
        table[x_series::FIRMWARE_VERSION.address as usize] = 48;
        table[x_series::ID.address as usize] = id;
        table[x_series::OPERATING_MODE.address as usize] = x_series::operating_mode::POSITION;
        let put = |t: &mut [u8], a: u16, v: u32| {
            t[a as usize..a as usize + 4].copy_from_slice(&v.to_le_bytes());
        };
        put(&mut table, x_series::MAX_POSITION_LIMIT.address, 4095);
        put(&mut table, x_series::MIN_POSITION_LIMIT.address, 0);
        put(&mut table, x_series::PRESENT_POSITION.address, 2048);
        put(&mut table, x_series::GOAL_POSITION.address, 2048);
        Self {
            table,
            misbehaviour: None,
            last_packet: Instant::now(),
            goal_writes: Vec::new(),
        }
    }

    fn u8(&self, r: x_series_reg::Reg) -> u8 {
        self.table[r as usize]
    }

    fn i32_at(&self, address: u16) -> i32 {
        let a = address as usize;
        i32::from_le_bytes([
            self.table[a],
            self.table[a + 1],
            self.table[a + 2],
            self.table[a + 3],
        ])
    }

    fn set_i32(&mut self, address: u16, v: i32) {
        let a = address as usize;
        self.table[a..a + 4].copy_from_slice(&v.to_le_bytes());
    }

    fn torque_on(&self) -> bool {
        self.u8(x_series_reg::TORQUE) == 1
    }

    fn error_byte(&self) -> u8 {
        if self.u8(x_series_reg::HW_ERROR) != 0 {
            status_error::ALERT
        } else {
            0
        }
    }

    fn read(&self, address: u16, length: u16) -> Option<Vec<u8>> {
        let end = usize::from(address) + usize::from(length);
        if length == 0 || end > self.table.len() {
            return None;
        }
        let mut out = self.table[usize::from(address)..end].to_vec();
        if let Some(Misbehaviour::WrongModel(m)) = self.misbehaviour {
            for (k, b) in m.to_le_bytes().iter().enumerate() {
                if (usize::from(address)..end).contains(&k) {
                    out[k - usize::from(address)] = *b;
                }
            }
        }
        Some(out)
    }

    /// Applies a write; returns the status error number (0 = accepted).
    fn write(&mut self, address: u16, data: &[u8]) -> u8 {
        let start = usize::from(address);
        let end = start + data.len();
        if data.is_empty() || end > self.table.len() {
            return status_error::DATA_LENGTH;
        }
        if start < usize::from(x_series::FIRMWARE_VERSION.address) + 1 {
            return status_error::ACCESS;
        }
        if start < usize::from(x_series::RAM_START) && self.torque_on() {
            return status_error::ACCESS;
        }
        let hw_error = self.u8(x_series_reg::HW_ERROR) != 0;
        let watchdog_tripped = self.u8(x_series_reg::WATCHDOG) == 0xFF;
        let goal = x_series::GOAL_POSITION.address as usize;
        let touches_goal = start <= goal && goal + 4 <= end;
        if touches_goal && watchdog_tripped {
            // A tripped watchdog freezes the goal until Bus_Watchdog is written 0.
            return status_error::DATA_RANGE;
        }
        let torque = x_series::TORQUE_ENABLE.address as usize;
        if (start..end).contains(&torque) && data[torque - start] == 1 && hw_error {
            return status_error::RESULT_FAIL;
        }
        let watchdog = x_series::BUS_WATCHDOG.address as usize;
        if (start..end).contains(&watchdog) {
            let v = data[watchdog - start];
            if watchdog_tripped && v != 0 {
                return status_error::DATA_RANGE;
            }
        }
        self.table[start..end].copy_from_slice(data);
        if touches_goal {
            let lo = self.i32_at(x_series::MIN_POSITION_LIMIT.address);
            let hi = self.i32_at(x_series::MAX_POSITION_LIMIT.address);
            let g = self.i32_at(x_series::GOAL_POSITION.address);
            self.goal_writes.push(g);
            let g = g.clamp(lo, hi);
            self.set_i32(x_series::GOAL_POSITION.address, g);
        }
        self.follow();
        0
    }

    /// An ideal servo: it is wherever it was told to be.
    fn follow(&mut self) {
        if !self.torque_on() {
            self.set_i32(x_series::PRESENT_VELOCITY.address, 0);
            return;
        }
        match self.u8(x_series_reg::MODE) {
            x_series::operating_mode::POSITION => {
                let g = self.i32_at(x_series::GOAL_POSITION.address);
                self.set_i32(x_series::PRESENT_POSITION.address, g);
                self.set_i32(x_series::PRESENT_VELOCITY.address, 0);
            }
            x_series::operating_mode::VELOCITY => {
                let v = self.i32_at(x_series::GOAL_VELOCITY.address);
                self.set_i32(x_series::PRESENT_VELOCITY.address, v);
            }
            _ => {}
        }
    }

    fn tick_watchdog(&mut self, now: Instant) {
        let units = self.u8(x_series_reg::WATCHDOG);
        if units == 0 || units == 0xFF || !self.torque_on() {
            return;
        }
        let limit = Duration::from_millis(u64::from(units) * u64::from(x_series::WATCHDOG_UNIT_MS));
        if now.duration_since(self.last_packet) > limit {
            self.table[x_series_reg::WATCHDOG as usize] = 0xFF;
            // Stop where it is.
            let p = self.i32_at(x_series::PRESENT_POSITION.address);
            self.set_i32(x_series::GOAL_POSITION.address, p);
            self.set_i32(x_series::PRESENT_VELOCITY.address, 0);
        }
    }
}

/// Byte addresses of the one-byte registers the emulator consults.
mod x_series_reg {
    pub type Reg = u16;
    pub const MODE: Reg = 11;
    pub const TORQUE: Reg = 64;
    pub const HW_ERROR: Reg = 70;
    pub const WATCHDOG: Reg = 98;
}

#[derive(Debug, Default)]
struct Shared {
    servos: BTreeMap<u8, Servo>,
    counters: EmulatorCounters,
}

/// A running emulator. Dropping it (or `unplug`) stops its thread and closes its port end.
#[derive(Debug)]
pub struct DynamixelEmulator {
    shared: Arc<Mutex<Shared>>,
    stop: Arc<AtomicBool>,
    thread: Option<JoinHandle<()>>,
}

impl DynamixelEmulator {
    /// Starts an emulator on `port` with servos `(id, model number)`.
    pub fn spawn(mut port: SerialPort, servos: &[(u8, u16)]) -> std::io::Result<Self> {
        let mut shared = Shared::default();
        for &(id, model) in servos {
            shared.servos.insert(id, Servo::new(id, model));
        }
        let shared = Arc::new(Mutex::new(shared));
        let stop = Arc::new(AtomicBool::new(false));
        // Short reads keep the watchdog and the stop flag responsive.
        port.set_read_timeout(Duration::from_millis(2))?;
        let thread = {
            let shared = Arc::clone(&shared);
            let stop = Arc::clone(&stop);
            std::thread::Builder::new()
                .name("dynamixel-emulator".into())
                .spawn(move || run(port, &shared, &stop))?
        };
        Ok(Self {
            shared,
            stop,
            thread: Some(thread),
        })
    }

    fn lock(&self) -> MutexGuard<'_, Shared> {
        self.shared.lock().unwrap_or_else(|p| p.into_inner())
    }

    /// Makes servo `id` misbehave (`None` = behave again).
    pub fn set_misbehaviour(&self, id: u8, m: Option<Misbehaviour>) {
        let mut s = self.lock();
        if let Some(servo) = s.servos.get_mut(&id) {
            servo.misbehaviour = m;
            let hw = match m {
                Some(Misbehaviour::HardwareError(bits)) => bits,
                _ => 0,
            };
            servo.table[x_series_reg::HW_ERROR as usize] = hw;
            if hw != 0 {
                // The X-series shuts torque off on a hardware error (Shutdown register).
                servo.table[x_series_reg::TORQUE as usize] = 0;
            }
        }
    }

    /// Reads `size` (1, 2 or 4) bytes of servo `id`'s table as an unsigned value.
    pub fn register(&self, id: u8, address: u16, size: u16) -> Option<u32> {
        let s = self.lock();
        let servo = s.servos.get(&id)?;
        let bytes = servo
            .table
            .get(usize::from(address)..usize::from(address + size))?;
        let mut b = [0u8; 4];
        b[..bytes.len()].copy_from_slice(bytes);
        Some(u32::from_le_bytes(b))
    }

    /// Goal_Position of servo `id`.
    pub fn goal_position(&self, id: u8) -> Option<i32> {
        self.lock()
            .servos
            .get(&id)
            .map(|s| s.i32_at(x_series::GOAL_POSITION.address))
    }

    /// Present_Position of servo `id`.
    pub fn present_position(&self, id: u8) -> Option<i32> {
        self.lock()
            .servos
            .get(&id)
            .map(|s| s.i32_at(x_series::PRESENT_POSITION.address))
    }

    /// Moves servo `id` by hand (as if pushed while limp): sets its present position.
    pub fn set_present_position(&self, id: u8, ticks: i32) {
        if let Some(s) = self.lock().servos.get_mut(&id) {
            s.set_i32(x_series::PRESENT_POSITION.address, ticks);
        }
    }

    /// Torque_Enable of servo `id`.
    pub fn torque_enabled(&self, id: u8) -> Option<bool> {
        self.lock().servos.get(&id).map(|s| s.torque_on())
    }

    /// Whether servo `id`'s Bus_Watchdog has tripped.
    pub fn watchdog_tripped(&self, id: u8) -> Option<bool> {
        self.lock()
            .servos
            .get(&id)
            .map(|s| s.u8(x_series_reg::WATCHDOG) == 0xFF)
    }

    /// Every Goal_Position value servo `id` received, before its own limit clamp.
    pub fn goal_writes(&self, id: u8) -> Vec<i32> {
        self.lock()
            .servos
            .get(&id)
            .map(|s| s.goal_writes.clone())
            .unwrap_or_default()
    }

    /// What the emulator received so far.
    pub fn counters(&self) -> EmulatorCounters {
        self.lock().counters
    }

    /// Stops the emulator and closes its end of the port, as if the adapter were unplugged.
    pub fn unplug(mut self) {
        self.shutdown();
    }

    fn shutdown(&mut self) {
        self.stop.store(true, Ordering::Relaxed);
        if let Some(t) = self.thread.take() {
            let _ = t.join();
        }
    }
}

impl Drop for DynamixelEmulator {
    fn drop(&mut self) {
        self.shutdown();
    }
}

fn run(port: SerialPort, shared: &Mutex<Shared>, stop: &AtomicBool) {
    let mut buf: Vec<u8> = Vec::with_capacity(4096);
    let mut chunk = [0u8; 1024];
    while !stop.load(Ordering::Relaxed) {
        match port.read(&mut chunk) {
            Ok(0) => {}
            Ok(n) => buf.extend_from_slice(&chunk[..n]),
            Err(e) if e.kind() == std::io::ErrorKind::TimedOut => {}
            Err(e) if e.kind() == std::io::ErrorKind::Interrupted => {}
            // The other end went away (EIO on a pty): wait for the stop flag.
            Err(_) => std::thread::sleep(Duration::from_millis(2)),
        }
        let mut replies: Vec<u8> = Vec::new();
        {
            let mut s = shared.lock().unwrap_or_else(|p| p.into_inner());
            loop {
                match codec::decode_packet(&buf) {
                    DecodeStep::NeedMore => break,
                    DecodeStep::Skip(n) => {
                        buf.drain(..n);
                    }
                    DecodeStep::Corrupt { consumed, .. } => {
                        s.counters.crc_errors += 1;
                        buf.drain(..consumed);
                    }
                    DecodeStep::Packet { packet, consumed } => {
                        buf.drain(..consumed);
                        if packet.instruction != instruction::STATUS {
                            handle(&mut s, &packet, &mut replies);
                        }
                    }
                }
            }
            let now = Instant::now();
            for servo in s.servos.values_mut() {
                servo.tick_watchdog(now);
            }
        }
        if !replies.is_empty() && port.write_all(&replies).is_err() {
            // Host end closed; keep looping until told to stop.
        }
    }
}

fn reply(s: &mut Shared, id: u8, error: u8, params: &[u8], out: &mut Vec<u8>) {
    let Some(servo) = s.servos.get_mut(&id) else {
        return;
    };
    if let Some(Misbehaviour::DropReplies(n)) = servo.misbehaviour {
        servo.misbehaviour = n
            .checked_sub(1)
            .filter(|&k| k > 0)
            .map(Misbehaviour::DropReplies);
        return;
    }
    let misbehaviour = servo.misbehaviour;
    let error = error | servo.error_byte();
    if misbehaviour == Some(Misbehaviour::Silent) {
        return;
    }
    let Ok(mut packet) = codec::encode_status(id, error, params) else {
        return;
    };
    if misbehaviour == Some(Misbehaviour::CorruptCrc)
        && let Some(last) = packet.last_mut()
    {
        *last ^= 0x5A;
    }
    if misbehaviour == Some(Misbehaviour::ShortLength) && packet.len() > 6 {
        packet[5] = 1;
        packet[6] = 0;
    }
    s.counters.replies += 1;
    out.extend_from_slice(&packet);
}

fn handle(s: &mut Shared, p: &RawPacket, out: &mut Vec<u8>) {
    s.counters.instructions += 1;
    let now = Instant::now();
    // Any packet on the bus feeds every servo's watchdog it is addressed to.
    let targets: Vec<u8> = if p.id == BROADCAST_ID {
        s.servos.keys().copied().collect()
    } else {
        vec![p.id]
    };
    for id in &targets {
        if let Some(servo) = s.servos.get_mut(id) {
            servo.last_packet = now;
        }
    }
    match p.instruction {
        instruction::PING => {
            for id in targets {
                let model = match s.servos.get(&id) {
                    Some(servo) => servo
                        .read(x_series::MODEL_NUMBER.address, 2)
                        .unwrap_or_default(),
                    None => continue,
                };
                let mut params = model;
                params.push(48);
                reply(s, id, 0, &params, out);
            }
        }
        instruction::READ if p.id != BROADCAST_ID => {
            let (err, data) = match parse_read_params(&p.body) {
                Ok(r) => match s
                    .servos
                    .get(&p.id)
                    .and_then(|sv| sv.read(r.address, r.length))
                {
                    Some(d) => (0, d),
                    None => (status_error::DATA_LENGTH, Vec::new()),
                },
                Err(_) => (status_error::DATA_LENGTH, Vec::new()),
            };
            reply(s, p.id, err, &data, out);
        }
        instruction::WRITE => {
            let err = match parse_write_params(&p.body) {
                Ok(w) => {
                    let mut err = 0;
                    for id in &targets {
                        if let Some(servo) = s.servos.get_mut(id) {
                            err = servo.write(w.address, &w.data);
                        }
                    }
                    err
                }
                Err(_) => status_error::DATA_LENGTH,
            };
            if p.id != BROADCAST_ID {
                reply(s, p.id, err, &[], out);
            }
        }
        instruction::SYNC_WRITE if p.id == BROADCAST_ID => {
            s.counters.sync_writes += 1;
            if let Ok(sw) = parse_sync_write_params(&p.body) {
                for (id, data) in sw.entries {
                    if let Some(servo) = s.servos.get_mut(&id) {
                        let _ = servo.write(sw.address, &data);
                    }
                }
            }
        }
        instruction::SYNC_READ if p.id == BROADCAST_ID => {
            s.counters.sync_reads += 1;
            if let Ok(sr) = parse_sync_read_params(&p.body) {
                for id in sr.ids {
                    let data = s
                        .servos
                        .get(&id)
                        .and_then(|sv| sv.read(sr.address, sr.length));
                    match data {
                        Some(d) => reply(s, id, 0, &d, out),
                        None => reply(s, id, status_error::DATA_LENGTH, &[], out),
                    }
                }
            }
        }
        _ => {
            if p.id != BROADCAST_ID {
                reply(s, p.id, status_error::INSTRUCTION, &[], out);
            }
        }
    }
}

#[cfg(test)]
#[allow(clippy::unwrap_used)]
mod tests {
    use super::*;

    #[test]
    fn eeprom_write_needs_torque_off_and_goal_clamps_to_limits() {
        let mut s = Servo::new(1, 1020);
        assert_eq!(s.write(x_series::OPERATING_MODE.address, &[1]), 0);
        assert_eq!(s.write(x_series::TORQUE_ENABLE.address, &[1]), 0);
        assert_eq!(
            s.write(x_series::OPERATING_MODE.address, &[3]),
            status_error::ACCESS
        );
        assert_eq!(s.write(0, &[0, 0]), status_error::ACCESS);
        let mut s = Servo::new(1, 1020);
        s.write(x_series::TORQUE_ENABLE.address, &[1]);
        s.write(x_series::GOAL_POSITION.address, &5000i32.to_le_bytes());
        assert_eq!(s.i32_at(x_series::GOAL_POSITION.address), 4095);
        assert_eq!(s.i32_at(x_series::PRESENT_POSITION.address), 4095);
        assert_eq!(s.goal_writes, vec![5000]);
    }

    #[test]
    fn watchdog_trips_and_freezes_goal() {
        let mut s = Servo::new(1, 1020);
        s.write(x_series::TORQUE_ENABLE.address, &[1]);
        s.write(x_series::BUS_WATCHDOG.address, &[1]);
        let later = s.last_packet + Duration::from_millis(25);
        s.tick_watchdog(later);
        assert_eq!(s.u8(x_series_reg::WATCHDOG), 0xFF);
        assert_eq!(
            s.write(x_series::GOAL_POSITION.address, &100i32.to_le_bytes()),
            status_error::DATA_RANGE
        );
        assert_eq!(s.write(x_series::BUS_WATCHDOG.address, &[0]), 0);
        assert_eq!(
            s.write(x_series::GOAL_POSITION.address, &100i32.to_le_bytes()),
            0
        );
    }

    #[test]
    fn wrong_model_shows_in_reads() {
        let mut s = Servo::new(1, 1020);
        s.misbehaviour = Some(Misbehaviour::WrongModel(1060));
        assert_eq!(s.read(0, 2).unwrap(), 1060u16.to_le_bytes().to_vec());
        assert_eq!(s.read(1, 1).unwrap(), vec![(1060u16 >> 8) as u8]);
    }
}
