//! Volume rendering forward + backward at 2^16 rays x 64 samples, per
//! backend, in samples/s (criterion's element throughput).

use criterion::{criterion_group, criterion_main, Criterion, Throughput};
use yamata::kernels::volume_render::{RayResult, Sample};
use yamata_nerf::render::{composite, composite_backward, CompositeGrads, Compositor, PackedRays, DEFAULT_MIN_TRANSMITTANCE};
use yamata::{Recording, SubmitOptions, TypedBuffer};

const RAYS: usize = 1 << 16;
const SAMPLES_PER_RAY: usize = 64;

/// A deterministic, varied batch: densities that let most rays march to the
/// end (so the work is the full 64 samples), colors in [0, 1].
/// Samples, ray ranges, backgrounds and output gradients.
type Inputs = (Vec<Sample>, Vec<[u32; 2]>, Vec<f32>, Vec<[f32; 4]>);

fn inputs() -> Inputs {
    let mut state = 0x2545_f491_4f6c_dd1du64;
    let mut next = move || {
        state ^= state << 13;
        state ^= state >> 7;
        state ^= state << 17;
        (state >> 40) as f32 / (1u64 << 24) as f32
    };
    let samples: Vec<Sample> = (0..RAYS * SAMPLES_PER_RAY)
        .map(|k| Sample {
            sigma: 2.0 * next(),
            r: next(),
            g: next(),
            b: next(),
            delta: 1.0 / 64.0,
            t: (k % SAMPLES_PER_RAY) as f32 / 64.0,
        })
        .collect();
    let rays = (0..RAYS).map(|i| [(i * SAMPLES_PER_RAY) as u32, SAMPLES_PER_RAY as u32]).collect();
    let bg = vec![1.0; 3 * RAYS];
    let grads = (0..RAYS).map(|_| [next() - 0.5, next() - 0.5, next() - 0.5, 0.1]).collect();
    (samples, rays, bg, grads)
}

fn bench(c: &mut Criterion) {
    let (samples, rays, bg, grads) = inputs();
    let mut group = c.benchmark_group("volume_render_fwd_bwd_64k_rays_x64");
    group.sample_size(10);
    group.throughput(Throughput::Elements((RAYS * SAMPLES_PER_RAY) as u64));
    for device in yamata_benches::devices() {
        let d = device.as_ref();
        let setup = || -> yamata::Result<_> {
            let vr = Compositor::new(d)?;
            Ok((
                vr,
                TypedBuffer::from_slice(d, &samples)?,
                TypedBuffer::from_slice(d, &rays)?,
                TypedBuffer::from_slice(d, &bg)?,
                TypedBuffer::<RayResult>::new(d, RAYS)?,
                TypedBuffer::from_slice(d, &grads)?,
                TypedBuffer::<[f32; 4]>::new(d, samples.len())?,
                TypedBuffer::<f32>::new(d, 3 * RAYS)?,
            ))
        };
        let (vr, s, r, b, res, g, gs, gb) = match setup() {
            Ok(v) => v,
            Err(e) => {
                eprintln!("bench: {}: {e}", yamata_benches::label(d));
                continue;
            }
        };
        let batch = PackedRays {
            samples: s.buffer(),
            ranges: r.buffer(),
            background: b.buffer(),
            n_rays: RAYS as u32,
            min_transmittance: DEFAULT_MIN_TRANSMITTANCE,
        };
        let mut rec = Recording::new();
        composite(&mut rec, d, &vr, &batch, res.buffer());
        composite_backward(
            &mut rec,
            d,
            &vr,
            &batch,
            res.buffer(),
            &CompositeGrads { d_results: g.buffer(), d_samples: gs.buffer(), d_background: gb.buffer() },
        );
        group.bench_function(yamata_benches::label(d), |bencher| {
            bencher.iter(|| {
                if let Err(e) = rec.submit(d, SubmitOptions::default()) {
                    panic!("{}: {e}", yamata_benches::label(d));
                }
            })
        });
    }
    group.finish();
}

criterion_group!(benches, bench);
criterion_main!(benches);
