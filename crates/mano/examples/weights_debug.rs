fn main() {
    let h = mano::open_hand();
    let labels = h.part_labels();
    let mut edges = vec![];
    for f in &h.faces {
        for k in 0..3 {
            let (a, b) = (f[k] as usize, f[(k + 1) % 3] as usize);
            if labels[a] == labels[b] && labels[a] != mano::Part::Palm {
                let d: f64 = (0..16)
                    .map(|j| (h.weights[a * 16 + j] - h.weights[b * 16 + j]).abs())
                    .sum();
                edges.push((d, a, b));
            }
        }
    }
    edges.sort_by(|x, y| y.0.total_cmp(&x.0));
    for (d, a, b) in edges.iter().take(8) {
        let fmt = |i: usize| {
            h.weights[i * 16..(i + 1) * 16]
                .iter()
                .enumerate()
                .filter(|(_, w)| **w > 0.01)
                .map(|(j, w)| format!("{j}:{w:.2}"))
                .collect::<Vec<_>>()
                .join(" ")
        };
        println!(
            "{d:.2} {:?} v{a} {:?} [{}] | v{b} {:?} [{}]",
            labels[*a],
            h.v_template[*a].map(|x| (x * 1000.0).round()),
            fmt(*a),
            h.v_template[*b].map(|x| (x * 1000.0).round()),
            fmt(*b)
        );
    }
    let n = edges.iter().filter(|e| e.0 > 1.0).count();
    println!("{n} edges > 1.0 of {}", edges.len());
}
