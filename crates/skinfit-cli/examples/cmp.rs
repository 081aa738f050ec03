use skinfit_cli::gltf_read::{read_gltf, ReadOptions};
use skinfit_cli::meshseq::read_pc2;
fn main() {
    let a: Vec<String> = std::env::args().collect();
    let opts = ReadOptions {
        clip: a.get(3).filter(|s| !s.is_empty()).cloned(),
        fps: a.get(4).map(|s| s.parse().unwrap()),
        merge: false,
    };
    let t = std::time::Instant::now();
    let s = match read_gltf(std::path::Path::new(&a[1]), &opts) {
        Ok(s) => s,
        Err(e) => {
            println!("ERR {e}");
            return;
        }
    };
    let el = t.elapsed();
    let ours = s.world_frames();
    let r = read_pc2(std::path::Path::new(&a[2])).unwrap();
    let n = r.points;
    let mut lo = [f64::INFINITY; 3];
    let mut hi = [f64::NEG_INFINITY; 3];
    for v in &r.frames[..n] {
        for c in 0..3 {
            lo[c] = lo[c].min(v[c] as f64);
            hi[c] = hi[c].max(v[c] as f64);
        }
    }
    let diag = (0..3).map(|c| (hi[c] - lo[c]).powi(2)).sum::<f64>().sqrt();
    if ours.len() != r.frames.len() {
        println!(
            "LEN MISMATCH ours {} ({} verts) ref {} ({} x {})",
            ours.len(),
            s.num_vertices(),
            r.frames.len(),
            n,
            r.samples()
        );
        return;
    }
    let worst = ours
        .iter()
        .zip(&r.frames)
        .map(|(p, q)| {
            (0..3)
                .map(|c| (p[c] as f64 - q[c] as f64).powi(2))
                .sum::<f64>()
                .sqrt()
        })
        .fold(0.0, f64::max);
    println!(
        "{}: groups {} frames {} verts {} max err/diag {:.3e} read {:.2?}",
        a[1],
        s.groups.len(),
        r.samples(),
        n,
        worst / diag,
        el
    );
}
