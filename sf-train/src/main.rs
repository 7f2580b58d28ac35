//! `sf-train`: the workstation side. For now it only carries `demo`, which runs the seed's
//! example through `sf-infer`; training, export and HIL arrive with their issues.

fn main() {
    println!("sf-train skeleton");
}
