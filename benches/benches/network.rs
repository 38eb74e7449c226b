//! One training step of the whole instant-NGP network (hash grid -> density
//! MLP -> SH + glue -> color MLP -> L2 losses -> backward -> Adam) at 2^16
//! samples, per backend, as one submission: samples/s.

use criterion::{criterion_group, criterion_main, Criterion, Throughput};
use yamata::{Recording, SubmitOptions, TypedBuffer};
use yamata_nerf::model::adam::{Adam, AdamConfig};
use yamata_nerf::model::loss::{Loss, LossBatch, LossConfig};
use yamata_nerf::model::network::{NerfNetwork, NetworkBatch, NetworkConfig};

const N: usize = 1 << 16;

fn bench(c: &mut Criterion) {
    let mut state = 0x9e37_79b9_7f4a_7c15u64;
    let mut next = move || {
        state ^= state << 13;
        state ^= state >> 7;
        state ^= state << 17;
        (state >> 40) as f32 / (1u64 << 24) as f32
    };
    let pos: Vec<f32> = (0..3 * N).map(|_| next()).collect();
    let dir: Vec<f32> = (0..N)
        .flat_map(|_| {
            let v = [next() - 0.5, next() - 0.5, next() - 0.5 + 1e-3];
            let l = (v[0] * v[0] + v[1] * v[1] + v[2] * v[2]).sqrt();
            v.map(|x| x / l)
        })
        .collect();
    let sigma_t: Vec<f32> = (0..N).map(|_| next() * 2.0).collect();
    let rgb_t: Vec<f32> = (0..3 * N).map(|_| next()).collect();

    let mut group = c.benchmark_group("network_train_step_64k");
    group.sample_size(10);
    group.throughput(Throughput::Elements(N as u64));
    for device in yamata_benches::devices() {
        let d = device.as_ref();
        let label = yamata_benches::label(d);
        let setup = || -> Result<_, String> {
            let e = |x: &dyn std::fmt::Display| x.to_string();
            let net = NerfNetwork::new(d, NetworkConfig::instant_ngp(1.0), N as u32, 1).map_err(|x| e(&x))?;
            let adam = Adam::new(d, AdamConfig::default(), net.param_groups()).map_err(|x| e(&x))?;
            let loss = Loss::new(d, LossConfig::L2).map_err(|x| e(&x))?;
            let up = |v: &[f32]| TypedBuffer::from_slice(d, v).map_err(|x| e(&x));
            let new = |n: usize| TypedBuffer::<f32>::new(d, n).map_err(|x| e(&x));
            Ok((
                net,
                adam,
                loss,
                [up(&pos)?, up(&dir)?, up(&sigma_t)?, up(&rgb_t)?],
                [new(N)?, new(3 * N)?, new(N)?, new(3 * N)?, new(1)?, new(1)?],
            ))
        };
        let (net, adam, loss, [p, dr, st, rt], [sigma, rgb, ds, drgb, l1, l2]) = match setup() {
            Ok(v) => v,
            Err(e) => {
                eprintln!("bench: {label}: {e}");
                continue;
            }
        };
        let batch = NetworkBatch { positions: p.buffer(), directions: dr.buffer(), n: N as u32, sigma: sigma.buffer(), rgb: rgb.buffer(), reuse: None };
        group.bench_function(&label, |b| {
            b.iter(|| {
                let mut rec = Recording::new();
                let step = (|| -> Result<(), String> {
                    let e = |x: &dyn std::fmt::Display| x.to_string();
                    net.record_forward(&mut rec, d, batch).map_err(|x| e(&x))?;
                    let lb = |pred, target, grad, channels| LossBatch {
                        pred,
                        pred_stride: channels,
                        target,
                        weight: None,
                        grad,
                        grad_stride: channels,
                        n_rows: N as u32,
                        channels,
                    };
                    loss.record(&mut rec, &lb(sigma.buffer(), st.buffer(), ds.buffer(), 1), l1.buffer()).map_err(|x| e(&x))?;
                    loss.record(&mut rec, &lb(rgb.buffer(), rt.buffer(), drgb.buffer(), 3), l2.buffer()).map_err(|x| e(&x))?;
                    net.record_backward(&mut rec, d, p.buffer(), N as u32, ds.buffer(), drgb.buffer()).map_err(|x| e(&x))?;
                    adam.record_step(&mut rec, d);
                    rec.submit(d, SubmitOptions::default()).map_err(|x| e(&x))?;
                    Ok(())
                })();
                if let Err(e) = step {
                    panic!("{label}: {e}");
                }
            })
        });
    }
    group.finish();
}

criterion_group!(benches, bench);
criterion_main!(benches);
