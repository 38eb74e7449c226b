//! Device buffers: allocation, upload, download.
//!
//! Every buffer is `STORAGE | COPY_SRC | COPY_DST`: bindable by any kernel
//! and usable by fills and copies. Host access goes through the queue
//! (upload) and a `MAP_READ` staging buffer (download), both ordered after
//! every earlier submission.

use std::any::Any;
use std::sync::mpsc;
use std::time::{Duration, Instant};

use yamata_compute::{Buffer, BufferHandle, Error, Result};

use crate::device::WgpuDevice;
use crate::errors::{driver, poll_once, wait, ErrorScope};

/// How long a finished submission's mapping callback may take to arrive.
const MAP_CALLBACK_TIMEOUT: Duration = Duration::from_secs(30);

/// The wgpu buffer behind a `yamata_compute::Buffer`.
#[derive(Debug)]
pub struct WgpuBuffer {
    pub(crate) buffer: wgpu::Buffer,
    /// Which [`WgpuDevice`] made it (buffers of another device are refused).
    pub(crate) device_id: u64,
}

impl BufferHandle for WgpuBuffer {
    fn as_any(&self) -> &dyn Any {
        self
    }
}

impl WgpuDevice {
    /// The wgpu buffer of `buffer`, if it was made by this device.
    pub(crate) fn own_buffer<'b>(&self, buffer: &'b Buffer) -> Result<&'b wgpu::Buffer> {
        let b = buffer.backend::<WgpuBuffer>()?;
        if b.device_id != self.id {
            return Err(Error::ForeignObject("buffer"));
        }
        Ok(&b.buffer)
    }

    pub(crate) fn alloc_buffer(&self, bytes: u64) -> Result<Buffer> {
        self.lost.check()?;
        #[allow(clippy::manual_is_multiple_of)] // is_multiple_of needs Rust 1.87; MSRV is 1.85
        if bytes == 0 || bytes % 4 != 0 {
            return Err(Error::BufferRange(format!(
                "allocation of {bytes} bytes: the size must be a non-zero multiple of 4"
            )));
        }
        let max = self.info.caps.max_buffer_bytes;
        if bytes > max {
            return Err(Error::BufferRange(format!(
                "allocation of {bytes} bytes exceeds the device's largest storage buffer ({max} bytes)"
            )));
        }
        let scope = ErrorScope::push(&self.device);
        let buffer = self.device.create_buffer(&wgpu::BufferDescriptor {
            label: Some("yamata buffer"),
            size: bytes,
            usage: wgpu::BufferUsages::STORAGE
                | wgpu::BufferUsages::COPY_SRC
                | wgpu::BufferUsages::COPY_DST,
            mapped_at_creation: false,
        });
        match scope.pop() {
            None => {}
            Some(wgpu::Error::OutOfMemory { .. }) => {
                return Err(Error::OutOfMemory {
                    device: self.info.name.clone(),
                    bytes,
                })
            }
            Some(e) => {
                return Err(driver(format!(
                    "creating a {bytes}-byte buffer: {}",
                    crate::errors::describe(&e)
                )))
            }
        }
        let handle = WgpuBuffer {
            buffer,
            device_id: self.id,
        };
        Ok(Buffer::from_handle(std::sync::Arc::new(handle), bytes))
    }

    pub(crate) fn write_buffer(&self, buffer: &Buffer, offset: u64, data: &[u8]) -> Result<()> {
        buffer.check_range(offset, data.len() as u64)?;
        let target = self.own_buffer(buffer)?;
        self.lost.check()?;
        if data.is_empty() {
            return Ok(());
        }
        let scope = ErrorScope::push(&self.device);
        // wgpu copies `data` into staging memory now and schedules the copy
        // at the start of the next submission, after all earlier ones; the
        // empty submit makes that happen now.
        self.queue.write_buffer(target, offset, data);
        let index = self.queue.submit(std::iter::empty());
        scope.check("uploading to a buffer")?;
        wait(&self.device, &self.lost, index)
    }

    pub(crate) fn read_buffer(&self, buffer: &Buffer, offset: u64, out: &mut [u8]) -> Result<()> {
        let len = out.len() as u64;
        buffer.check_range(offset, len)?;
        let source = self.own_buffer(buffer)?;
        self.lost.check()?;
        if len == 0 {
            return Ok(());
        }
        let scope = ErrorScope::push(&self.device);
        let staging = self.device.create_buffer(&wgpu::BufferDescriptor {
            label: Some("yamata readback"),
            size: len,
            usage: wgpu::BufferUsages::MAP_READ | wgpu::BufferUsages::COPY_DST,
            mapped_at_creation: false,
        });
        let mut encoder = self
            .device
            .create_command_encoder(&wgpu::CommandEncoderDescriptor {
                label: Some("yamata read"),
            });
        encoder.copy_buffer_to_buffer(source, offset, &staging, 0, len);
        let index = self.queue.submit([encoder.finish()]);
        match scope.pop() {
            None => {}
            Some(wgpu::Error::OutOfMemory { .. }) => {
                return Err(Error::OutOfMemory {
                    device: self.info.name.clone(),
                    bytes: len,
                })
            }
            Some(e) => {
                return Err(driver(format!(
                    "downloading a buffer: {}",
                    crate::errors::describe(&e)
                )))
            }
        }
        self.map_and_copy(&staging, index, out)
    }

    /// Map `staging` (a `MAP_READ` buffer last used by submission `index`)
    /// and copy its first `out.len()` bytes out.
    pub(crate) fn map_and_copy(
        &self,
        staging: &wgpu::Buffer,
        index: wgpu::SubmissionIndex,
        out: &mut [u8],
    ) -> Result<()> {
        let len = out.len() as u64;
        let (tx, rx) = mpsc::channel();
        let scope = ErrorScope::push(&self.device);
        staging.map_async(wgpu::MapMode::Read, 0..len, move |result| {
            // The receiver lives until after the wait below; a failed send
            // only means the caller already gave up.
            let _ = tx.send(result);
        });
        scope.check("mapping a readback buffer")?;
        wait(&self.device, &self.lost, index)?;
        // The mapping callback runs inside *some* thread's poll: usually the
        // wait above, but when threads share the device another thread's
        // poll may have collected it and be about to run it. So wait for it
        // a little, polling, rather than assume it has run.
        let deadline = Instant::now() + MAP_CALLBACK_TIMEOUT;
        loop {
            match rx.try_recv() {
                Ok(Ok(())) => break,
                Ok(Err(e)) => return Err(driver(format!("mapping a readback buffer: {e}"))),
                Err(mpsc::TryRecvError::Disconnected) => {
                    return Err(driver(
                        "mapping a readback buffer: wgpu dropped the mapping request",
                    ))
                }
                Err(mpsc::TryRecvError::Empty) if Instant::now() > deadline => {
                    return Err(driver(
                        "mapping a readback buffer: the mapping never completed",
                    ))
                }
                Err(mpsc::TryRecvError::Empty) => {
                    self.lost.check()?;
                    // Non-blocking: the work is done, only callbacks are left.
                    poll_once(&self.device);
                    std::thread::yield_now();
                }
            }
        }
        let result = match staging.get_mapped_range(0..len) {
            Ok(view) => {
                out.copy_from_slice(&view);
                Ok(())
            }
            Err(e) => Err(driver(format!("reading a mapped buffer: {e}"))),
        };
        staging.unmap();
        result
    }
}
