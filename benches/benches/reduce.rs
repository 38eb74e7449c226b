//! Sum of 2^24 f32 (64 MiB) per backend, in GB/s (criterion's byte throughput).

use criterion::{criterion_group, criterion_main, Criterion, Throughput};
use yamata::ops::reduce::Sum;
use yamata::{Recording, SubmitOptions, TypedBuffer};

const N: usize = 1 << 24;

fn bench(c: &mut Criterion) {
    let values: Vec<f32> = (0..N).map(|i| ((i * 7919) % 1000) as f32 * 1e-3).collect();
    let mut group = c.benchmark_group("reduce_sum_16M_f32");
    group.sample_size(10);
    group.throughput(Throughput::Bytes((N * 4) as u64));
    for device in yamata_benches::devices() {
        let d = device.as_ref();
        let setup = || -> yamata::Result<_> {
            Ok((Sum::new(d)?, TypedBuffer::from_slice(d, &values)?, TypedBuffer::<f32>::new(d, 1)?))
        };
        let (sum, input, out) = match setup() {
            Ok(v) => v,
            Err(e) => {
                eprintln!("bench: {}: {e}", yamata_benches::label(d));
                continue;
            }
        };
        let mut rec = Recording::new();
        sum.record(&mut rec, &input, &out, N as u32);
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
