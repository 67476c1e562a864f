use ward_rl::{bench::bench_updates, DdpgConfig};
fn main() {
    let cfg = DdpgConfig::paper(13, 1);
    println!("{:.0}", bench_updates(&cfg, 256, 30000).unwrap());
}
