//! Recording a command list into one wgpu submission.
//!
//! - Dispatch: a compute pass of its own. wgpu tracks buffer usage and puts
//!   the barriers in between passes (a storage write is never an "ordered"
//!   usage), so each command sees the previous ones' writes.
//! - Parameters: the uniform blocks of all dispatches share one buffer per
//!   submission, at offsets aligned to `min_uniform_buffer_offset_alignment`;
//!   each dispatch gets its own bind group.
//! - Fill: `clear_buffer` for zero; otherwise copies from a temporary buffer
//!   holding the pattern, which keeps the fill in order inside the submission.
//! - Copy: `copy_buffer_to_buffer` (through a temporary buffer when source
//!   and destination are the same buffer, which wgpu refuses).
//! - Timestamps: a begin/end query pair per measured command, resolved at
//!   the end of the same submission.

use yamata_compute::hal;
use yamata_compute::{Error, Result};
use yamata_kernelgen::BindingKind;

use crate::device::WgpuHal;

/// A validated command of this backend.
type Command<'a> = hal::Command<'a, WgpuHal>;
use crate::errors::{describe, driver, wait, ErrorScope};

/// Most bytes of fill pattern staged at once; larger fills repeat the copy.
const FILL_CHUNK_BYTES: u64 = 1 << 20;

impl WgpuHal {
    /// Record the (validated) commands into one submission, submit, wait;
    /// with `timestamps`, one device time per command.
    pub(crate) fn submit_commands(
        &self,
        commands: &[Command<'_>],
        measure: bool,
    ) -> Result<Vec<Option<u64>>> {
        let scope = ErrorScope::push(&self.device);
        let params = self.upload_params(commands);
        let timestamps = if measure {
            Timestamps::plan(&self.device, commands)
        } else {
            None
        };
        let mut encoder = self
            .device
            .create_command_encoder(&wgpu::CommandEncoderDescriptor {
                label: Some("yamata submit"),
            });
        // Temporary buffers; wgpu keeps them alive while the GPU uses them,
        // holding them here just makes that obvious.
        let mut temporaries = Vec::new();
        for (i, cmd) in commands.iter().enumerate() {
            self.record(
                &mut encoder,
                cmd,
                i,
                params.as_ref(),
                timestamps.as_ref(),
                &mut temporaries,
            )?;
        }
        let readback = timestamps
            .as_ref()
            .map(|t| t.resolve(&self.device, &mut encoder));
        let index = self.queue.submit([encoder.finish()]);
        if let Some(e) = scope.pop() {
            return Err(match e {
                wgpu::Error::OutOfMemory { .. } => Error::OutOfMemory {
                    device: self.info.name.clone(),
                    bytes: temporaries.iter().map(wgpu::Buffer::size).sum(),
                },
                e => driver(format!(
                    "recording or submitting commands: {}",
                    describe(&e)
                )),
            });
        }

        let Some((timestamps, readback)) = timestamps.zip(readback) else {
            wait(&self.device, &self.lost, index)?;
            // Asked for, but nothing was measurable (fills and copies without
            // encoder timestamps): still one entry per command.
            return Ok(if measure { vec![None; commands.len()] } else { Vec::new() });
        };
        let mut raw = vec![0u8; readback.size() as usize];
        self.map_and_copy(&readback, index, &mut raw)?;
        let ticks: Vec<u64> = raw
            .chunks_exact(8)
            .map(|c| u64::from_le_bytes([c[0], c[1], c[2], c[3], c[4], c[5], c[6], c[7]]))
            .collect();
        let period = f64::from(self.queue.get_timestamp_period());
        Ok((0..commands.len())
            .map(|i| {
                let (begin, end) = timestamps.pair(i)?;
                let (t0, t1) = (*ticks.get(begin as usize)?, *ticks.get(end as usize)?);
                // A reversed pair is a driver quirk, not a time: report nothing.
                let elapsed = t1.checked_sub(t0)?;
                Some((elapsed as f64 * period).round() as u64)
            })
            .collect())
    }

    /// One uniform buffer holding every dispatch's parameter block, and each
    /// command's offset into it (`None` for commands without parameters).
    fn upload_params(&self, commands: &[Command<'_>]) -> Option<Params> {
        let align = u64::from(self.device.limits().min_uniform_buffer_offset_alignment).max(4);
        let mut offsets = Vec::with_capacity(commands.len());
        let mut size = 0u64;
        for cmd in commands {
            match cmd {
                Command::Dispatch { params, .. } if !params.is_empty() => {
                    let offset = size.next_multiple_of(align);
                    offsets.push(Some(offset));
                    size = offset + (params.len() as u64).next_multiple_of(4);
                }
                _ => offsets.push(None),
            }
        }
        if size == 0 {
            return None;
        }
        let buffer = self.device.create_buffer(&wgpu::BufferDescriptor {
            label: Some("yamata params"),
            size,
            usage: wgpu::BufferUsages::UNIFORM,
            mapped_at_creation: true,
        });
        // A failed mapping (only after a failed creation, which the error
        // scope reports) leaves the buffer unwritten; the submission fails anyway.
        if let Ok(mut view) = buffer.get_mapped_range_mut(..) {
            for (cmd, offset) in commands.iter().zip(&offsets) {
                if let (Command::Dispatch { params, .. }, Some(offset)) = (cmd, offset) {
                    let start = *offset as usize;
                    view.slice(start..start + params.len())
                        .copy_from_slice(params);
                }
            }
        }
        buffer.unmap();
        Some(Params { buffer, offsets })
    }

    /// Record one command, between its timestamp queries when it has a pair.
    fn record(
        &self,
        encoder: &mut wgpu::CommandEncoder,
        cmd: &Command<'_>,
        index: usize,
        params: Option<&Params>,
        timestamps: Option<&Timestamps>,
        temporaries: &mut Vec<wgpu::Buffer>,
    ) -> Result<()> {
        let pair = timestamps.and_then(|t| Some((t, t.pair(index)?)));
        if let Command::Dispatch { kernel, interface, ref buffers, params: bytes, groups } = *cmd {
            let block = params.and_then(|p| Some((&p.buffer, p.offsets[index]?)));
            let bind_group = self.bind_group(kernel, interface, buffers, bytes, block)?;
            // Dispatches are timed by their compute pass.
            let mut pass = encoder.begin_compute_pass(&wgpu::ComputePassDescriptor {
                label: None,
                timestamp_writes: pair.map(|(t, (begin, end))| wgpu::ComputePassTimestampWrites {
                    query_set: t.set(begin),
                    beginning_of_pass_write_index: Some(t.local(begin)),
                    end_of_pass_write_index: Some(t.local(end)),
                }),
            });
            pass.set_pipeline(&kernel.pipeline);
            pass.set_bind_group(0, &bind_group, &[]);
            pass.dispatch_workgroups(groups[0], groups[1], groups[2]);
            return Ok(());
        }
        // Fills and copies are timed by encoder timestamps around them.
        if let Some((t, (begin, _))) = pair {
            encoder.write_timestamp(t.set(begin), t.local(begin));
        }
        match *cmd {
            // Nothing to do for zero bytes (and wgpu's copies want a non-empty range).
            Command::Fill { size: 0, .. } | Command::Copy { size: 0, .. } => {}
            Command::Fill { buffer, offset, size, value } => {
                self.record_fill(encoder, &buffer.raw.buffer, offset, size, value, temporaries)
            }
            Command::Copy { src, src_offset, dst, dst_offset, size, same_buffer } => {
                let (from, to) = (&src.raw.buffer, &dst.raw.buffer);
                if same_buffer {
                    // wgpu refuses copies within one buffer even when the
                    // ranges are disjoint (the core refused overlap).
                    let bounce = self.device.create_buffer(&wgpu::BufferDescriptor {
                        label: Some("yamata copy bounce"),
                        size,
                        usage: wgpu::BufferUsages::COPY_SRC | wgpu::BufferUsages::COPY_DST,
                        mapped_at_creation: false,
                    });
                    encoder.copy_buffer_to_buffer(from, src_offset, &bounce, 0, size);
                    encoder.copy_buffer_to_buffer(&bounce, 0, to, dst_offset, size);
                    temporaries.push(bounce);
                } else {
                    encoder.copy_buffer_to_buffer(from, src_offset, to, dst_offset, size);
                }
            }
            Command::Dispatch { .. } => {}
        }
        if let Some((t, (_, end))) = pair {
            encoder.write_timestamp(t.set(end), t.local(end));
        }
        Ok(())
    }

    /// A dispatch's bind group: its buffers in the interface's storage
    /// order, its parameter block at `block` (buffer, offset) if it has one.
    fn bind_group(
        &self,
        kernel: &crate::kernel::WgpuKernel,
        interface: &yamata_compute::EntryInterface,
        buffers: &[hal::Bound<'_, crate::buffer::WgpuBuffer>],
        bytes: &[u8],
        block: Option<(&wgpu::Buffer, u64)>,
    ) -> Result<wgpu::BindGroup> {
        let mut storage = buffers.iter();
        let mut entries = Vec::with_capacity(interface.bindings.len());
        for binding in &interface.bindings {
            let resource = if binding.kind == BindingKind::Uniform {
                let Some((buffer, offset)) = block else {
                    return Err(driver("internal: no parameter block recorded for a dispatch"));
                };
                wgpu::BindingResource::Buffer(wgpu::BufferBinding {
                    buffer,
                    offset,
                    size: wgpu::BufferSize::new(bytes.len() as u64),
                })
            } else {
                // The core checked the count; this cannot run dry.
                let b = storage
                    .next()
                    .ok_or_else(|| driver("internal: fewer buffers than storage bindings"))?;
                b.raw.buffer.as_entire_binding()
            };
            entries.push(wgpu::BindGroupEntry { binding: binding.binding, resource });
        }
        Ok(self.device.create_bind_group(&wgpu::BindGroupDescriptor {
            label: None,
            layout: &kernel.layout,
            entries: &entries,
        }))
    }

    /// A non-empty fill: `clear_buffer` for zero, otherwise copies from a
    /// temporary buffer holding the pattern (at most [`FILL_CHUNK_BYTES`],
    /// repeated), which keeps the fill in order inside the submission.
    fn record_fill(
        &self,
        encoder: &mut wgpu::CommandEncoder,
        target: &wgpu::Buffer,
        offset: u64,
        size: u64,
        value: u32,
        temporaries: &mut Vec<wgpu::Buffer>,
    ) {
        if value == 0 {
            encoder.clear_buffer(target, offset, Some(size));
            return;
        }
        let chunk = size.min(FILL_CHUNK_BYTES);
        let pattern = self.device.create_buffer(&wgpu::BufferDescriptor {
            label: Some("yamata fill pattern"),
            size: chunk,
            usage: wgpu::BufferUsages::COPY_SRC,
            mapped_at_creation: true,
        });
        if let Ok(mut view) = pattern.get_mapped_range_mut(..) {
            let bytes: Vec<u8> =
                value.to_le_bytes().iter().copied().cycle().take(chunk as usize).collect();
            view.slice(..).copy_from_slice(&bytes);
        }
        pattern.unmap();
        let end = offset + size;
        let mut at = offset;
        while at < end {
            let n = chunk.min(end - at);
            encoder.copy_buffer_to_buffer(&pattern, 0, target, at, n);
            at += n;
        }
        temporaries.push(pattern);
    }
}

/// The submission's parameter buffer.
struct Params {
    buffer: wgpu::Buffer,
    /// Per command, where its parameter block starts.
    offsets: Vec<Option<u64>>,
}

/// Timestamp queries of one submission: a (begin, end) pair per measured
/// command, in query sets of at most `QUERY_SET_MAX_QUERIES`.
///
/// Only commands that will really write both queries get a pair: resolving
/// a query that was never written can stall on some drivers.
struct Timestamps {
    sets: Vec<wgpu::QuerySet>,
    /// Per command, the global index of its begin query (end is the next).
    first: Vec<Option<u32>>,
    count: u32,
}

impl Timestamps {
    /// Dispatches are timed by compute-pass timestamps (`TIMESTAMP_QUERY`);
    /// fills and copies only with `TIMESTAMP_QUERY_INSIDE_ENCODERS`.
    fn plan(device: &wgpu::Device, commands: &[Command<'_>]) -> Option<Self> {
        let encoder_writes = device
            .features()
            .contains(wgpu::Features::TIMESTAMP_QUERY_INSIDE_ENCODERS);
        let mut count = 0u32;
        let first: Vec<Option<u32>> = commands
            .iter()
            .map(|cmd| {
                let measured = matches!(cmd, Command::Dispatch { .. }) || encoder_writes;
                measured.then(|| {
                    count += 2;
                    count - 2
                })
            })
            .collect();
        if count == 0 {
            return None;
        }
        let sets = (0..count.div_ceil(wgpu::QUERY_SET_MAX_QUERIES))
            .map(|s| {
                let n = (count - s * wgpu::QUERY_SET_MAX_QUERIES).min(wgpu::QUERY_SET_MAX_QUERIES);
                device.create_query_set(&wgpu::QuerySetDescriptor {
                    label: Some("yamata timestamps"),
                    ty: wgpu::QueryType::Timestamp,
                    count: n,
                })
            })
            .collect();
        Some(Self { sets, first, count })
    }

    fn pair(&self, command: usize) -> Option<(u32, u32)> {
        self.first
            .get(command)
            .copied()
            .flatten()
            .map(|b| (b, b + 1))
    }

    fn set(&self, query: u32) -> &wgpu::QuerySet {
        &self.sets[(query / wgpu::QUERY_SET_MAX_QUERIES) as usize]
    }

    fn local(&self, query: u32) -> u32 {
        query % wgpu::QUERY_SET_MAX_QUERIES
    }

    /// Resolve every query into a buffer the host can map.
    fn resolve(&self, device: &wgpu::Device, encoder: &mut wgpu::CommandEncoder) -> wgpu::Buffer {
        let bytes = u64::from(self.count) * u64::from(wgpu::QUERY_SIZE);
        let resolved = device.create_buffer(&wgpu::BufferDescriptor {
            label: Some("yamata timestamps resolved"),
            size: bytes,
            usage: wgpu::BufferUsages::QUERY_RESOLVE | wgpu::BufferUsages::COPY_SRC,
            mapped_at_creation: false,
        });
        for (s, set) in self.sets.iter().enumerate() {
            let first = s as u32 * wgpu::QUERY_SET_MAX_QUERIES;
            let n = (self.count - first).min(wgpu::QUERY_SET_MAX_QUERIES);
            // first * 8 is a multiple of 32 KiB, so of QUERY_RESOLVE_BUFFER_ALIGNMENT.
            encoder.resolve_query_set(
                set,
                0..n,
                &resolved,
                u64::from(first) * u64::from(wgpu::QUERY_SIZE),
            );
        }
        let readback = device.create_buffer(&wgpu::BufferDescriptor {
            label: Some("yamata timestamps readback"),
            size: bytes,
            usage: wgpu::BufferUsages::MAP_READ | wgpu::BufferUsages::COPY_DST,
            mapped_at_creation: false,
        });
        encoder.copy_buffer_to_buffer(&resolved, 0, &readback, 0, bytes);
        readback
    }
}
