//! Prints the `nn` throughput report (what `batchrl bench nn` shows):
//! `cargo run -p nn --release --example bench`.

fn main() {
    print!("{}", nn::bench::run(&nn::bench::BenchOptions::default()));
}
