//! The CSV export of a [`Table`]: the shown headers then the CSV-only extra columns, each cell
//! at full precision (its raw value), quoted where it holds a comma, a quote or a newline.

use super::Table;

fn csv_field(s: &str) -> String {
    if s.contains([',', '"', '\n']) {
        format!("\"{}\"", s.replace('"', "\"\""))
    } else {
        s.to_string()
    }
}

impl Table {
    /// A header line and one line per row, each ending in a newline.
    pub fn to_csv(&self) -> String {
        let mut head: Vec<String> = self.headers.iter().map(|h| csv_field(h)).collect();
        head.extend(self.csv_extra.iter().map(|(h, _)| csv_field(h)));
        let mut s = head.join(",") + "\n";
        for (i, r) in self.rows.iter().enumerate() {
            let mut f: Vec<String> = r.iter().map(|c| csv_field(&c.raw)).collect();
            f.extend(
                self.csv_extra
                    .iter()
                    .map(|(_, v)| csv_field(v.get(i).map(|x| x.as_str()).unwrap_or(""))),
            );
            s.push_str(&(f.join(",") + "\n"));
        }
        s
    }
}
