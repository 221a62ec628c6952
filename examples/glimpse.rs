//! Where a glimpse looks and what it sees: the patch boxes of GBAC's Atari retina
//! (3 patches of 40 on a 210x160 gray frame) at a location, and the glimpse of a frame
//! drawn as coarse text.
//!
//! ```text
//! cargo run --release --example glimpse -- 0.3 -0.5
//! ```
//!
//! The two numbers are the location `[row, col]` in `[-1, 1]` (default: the centre).

use gbac::glimpse::{FrameShape, Retina, RetinaConfig};

fn main() -> Result<(), Box<dyn std::error::Error>> {
    let args: Vec<f32> = std::env::args()
        .skip(1)
        .map(|a| a.parse::<f32>())
        .collect::<Result<_, _>>()
        .map_err(|e| format!("a location is two numbers in [-1, 1], e.g. `0.3 -0.5`: {e}"))?;
    let location = match args[..] {
        [] => [0.0, 0.0],
        [row, col] => [row, col],
        _ => return Err("give the location as two numbers, `row col`, or none".into()),
    };

    let shape = FrameShape::new(1, 210, 160);
    let retina = Retina::new(&RetinaConfig::new(40, 3), shape)?;
    // A frame with a bright diagonal band, so that each patch sees something different.
    let frame: Vec<u8> = (0..shape.height)
        .flat_map(|r| (0..shape.width).map(move |c| if (r + 2 * c) % 60 < 12 { 255 } else { 20 }))
        .collect();

    println!(
        "retina {} patches of {} on {} at [{}, {}]",
        retina.config().num_patches,
        retina.config().glimpse_size,
        shape,
        location[0],
        location[1]
    );
    for (i, [r0, c0, r1, c1]) in retina.boxes(location).into_iter().enumerate() {
        println!(
            "  patch {i}: rows {r0}..{r1}, cols {c0}..{c1} ({} px side)",
            r1 - r0
        );
    }

    let glimpse = retina.extract(&frame, &[location])?;
    let [_, g, _] = retina.glimpse_shape();
    let shades = [' ', '.', ':', '-', '=', '+', '*', '#', '%', '@'];
    println!("\nthe glimpse, patch by patch (every other row and column):");
    for row in (0..g).step_by(2) {
        let line: Vec<String> = glimpse
            .chunks_exact(g * g)
            .map(|patch| {
                (0..g)
                    .step_by(2)
                    .map(|col| shades[(patch[row * g + col] * 9.0).round() as usize])
                    .collect()
            })
            .collect();
        println!("  {}", line.join("   "));
    }
    Ok(())
}
