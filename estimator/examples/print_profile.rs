//! Prints the thesis's sensor profile as TOML (the source of `estimator/profiles/thesis.toml`).
fn main() {
    print!(
        "{}",
        estimator::sensors::SensorProfile::thesis().to_toml_string()
    );
}
