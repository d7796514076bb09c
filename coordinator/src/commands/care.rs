//! `hmas care`: the general checked CARE solver on a JSON file {"a","b","q","r","n"?}.

use std::path::Path;

use anyhow::{anyhow, bail, Context, Result};
use faer::Mat;
use hmas_model::riccati::care;

use crate::report;

fn json_matrix(v: &serde_json::Value, name: &str) -> Result<Mat<f64>> {
    let rows = v
        .get(name)
        .ok_or_else(|| anyhow!("missing `{name}` (a row-major array of arrays)"))?
        .as_array()
        .ok_or_else(|| anyhow!("`{name}` must be an array of rows"))?;
    if rows.is_empty() {
        bail!("`{name}` is empty");
    }
    let mut data = Vec::new();
    let mut cols = None;
    for (i, r) in rows.iter().enumerate() {
        let r = r
            .as_array()
            .ok_or_else(|| anyhow!("`{name}[{i}]` must be an array"))?;
        if *cols.get_or_insert(r.len()) != r.len() {
            bail!(
                "`{name}` is ragged: row {i} has {} entries, row 0 has {}",
                r.len(),
                cols.unwrap()
            );
        }
        for (j, x) in r.iter().enumerate() {
            data.push(
                x.as_f64()
                    .ok_or_else(|| anyhow!("`{name}[{i}][{j}]` is not a number"))?,
            );
        }
    }
    let c = cols.unwrap_or(0);
    Ok(Mat::from_fn(rows.len(), c, |i, j| data[i * c + j]))
}

pub fn run(input: &Path, json: bool) -> Result<()> {
    let text = std::fs::read_to_string(input)
        .with_context(|| format!("cannot read {}", input.display()))?;
    let v: serde_json::Value = serde_json::from_str(&text)
        .with_context(|| format!("{} is not valid JSON", input.display()))?;
    let a = json_matrix(&v, "a")?;
    let b = json_matrix(&v, "b")?;
    let q = json_matrix(&v, "q")?;
    let r = json_matrix(&v, "r")?;
    let n = match v.get("n") {
        Some(x) if !x.is_null() => Some(json_matrix(&v, "n")?),
        _ => None,
    };
    let sol = care(
        a.as_ref(),
        b.as_ref(),
        q.as_ref(),
        r.as_ref(),
        n.as_ref().map(|m| m.as_ref()),
    )
    .map_err(|e| {
        if e.code() == "dimension" {
            anyhow!("{}: {e} [{}]", input.display(), e.code())
        } else {
            anyhow!("no stabilising solution: {e} [{}]", e.code())
        }
    })?;
    if json {
        let doc = serde_json::json!({
            "x": report::mat_json(&sol.x),
            "k": report::mat_json(&sol.k),
            "residual": sol.residual,
            "closed_loop_poles": report::poles_json(&sol.closed_loop_poles),
            "newton_steps": sol.newton_steps,
            "route": sol.route.name(),
        });
        println!("{}", serde_json::to_string_pretty(&doc)?);
    } else {
        let show = |name: &str, m: &Mat<f64>| {
            println!("{name} ({}×{}):", m.nrows(), m.ncols());
            for i in 0..m.nrows() {
                let row: Vec<String> = (0..m.ncols())
                    .map(|j| format!("{:>14.6e}", m[(i, j)]))
                    .collect();
                println!("  {}", row.join(" "));
            }
        };
        show("X", &sol.x);
        show("K", &sol.k);
        println!(
            "relative residual: {:.3e}  ({} route, Newton–Kleinman steps: {})",
            sol.residual,
            sol.route.name(),
            sol.newton_steps
        );
        println!("closed-loop poles (A − BK):");
        for (re, im) in &sol.closed_loop_poles {
            println!("  {re:>14.6e} {im:+14.6e}i");
        }
    }
    Ok(())
}
