//! The `--offset NORTH EAST` argument of the benches that compare a mosaic's products with the truth at
//! the same place (the mosaic's absolute offset, mosaic − truth, from `geometry_truth`).

/// The two numbers after `--offset`; the error names the argument.
pub fn parse(args: &mut impl Iterator<Item = String>) -> Result<[f64; 2], String> {
    let mut offset = [0.0f64; 2];
    for o in offset.iter_mut() {
        *o = args
            .next()
            .ok_or("--offset needs north and east metres")?
            .parse()
            .map_err(|e| format!("--offset: {e}"))?;
    }
    Ok(offset)
}
