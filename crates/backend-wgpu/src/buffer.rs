//! Device buffers: allocation, upload, download.
//!
//! Every buffer is `STORAGE | COPY_SRC | COPY_DST`: bindable by any kernel
//! and usable by fills and copies. Host access goes through the queue
//! (upload) and a `MAP_READ` staging buffer (download), both ordered after
//! every earlier submission.

use std::sync::mpsc;
use std::time::{Duration, Instant};

use yamata_compute::{Error, Result};

use crate::device::WgpuHal;
use crate::errors::{driver, poll_once, wait, ErrorScope};

/// How long a finished submission's mapping callback may take to arrive.
const MAP_CALLBACK_TIMEOUT: Duration = Duration::from_secs(30);

/// The wgpu buffer behind a `yamata_compute::Buffer`.
#[derive(Debug)]
pub struct WgpuBuffer {
    pub(crate) buffer: wgpu::Buffer,
}

impl WgpuHal {
    /// A buffer of `bytes` (the core checked the size).
    pub(crate) fn alloc_buffer(&self, bytes: u64) -> Result<WgpuBuffer> {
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
        Ok(WgpuBuffer { buffer })
    }

    /// Upload (the core checked the range, which is not empty).
    pub(crate) fn write_buffer(&self, target: &WgpuBuffer, offset: u64, data: &[u8]) -> Result<()> {
        let scope = ErrorScope::push(&self.device);
        // wgpu copies `data` into staging memory now and schedules the copy
        // at the start of the next submission, after all earlier ones; the
        // empty submit makes that happen now.
        self.queue.write_buffer(&target.buffer, offset, data);
        let index = self.queue.submit(std::iter::empty());
        scope.check("uploading to a buffer")?;
        wait(&self.device, &self.lost, index)
    }

    /// Download (the core checked the range, which is not empty).
    pub(crate) fn read_buffer(&self, source: &WgpuBuffer, offset: u64, out: &mut [u8]) -> Result<()> {
        let len = out.len() as u64;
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
        encoder.copy_buffer_to_buffer(&source.buffer, offset, &staging, 0, len);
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
