//! The Markdown export of a [`Table`]: its caption, then a pipe table with the first column
//! left-aligned and the others right-aligned; cells show their rounded text.

use super::Table;

fn md_escape(s: &str) -> String {
    s.replace('|', "\\|")
}

impl Table {
    /// The caption, a blank line and the pipe table.
    pub fn to_markdown(&self) -> String {
        let mut s = format!("{}\n\n", self.caption);
        s.push_str(&format!(
            "| {} |\n",
            self.headers
                .iter()
                .map(|h| md_escape(h))
                .collect::<Vec<_>>()
                .join(" | ")
        ));
        s.push_str(&format!(
            "|{}\n",
            self.headers
                .iter()
                .enumerate()
                .map(|(i, _)| if i == 0 { "---|" } else { "---:|" })
                .collect::<String>()
        ));
        for r in &self.rows {
            s.push_str(&format!(
                "| {} |\n",
                r.iter()
                    .map(|c| md_escape(&c.text))
                    .collect::<Vec<_>>()
                    .join(" | ")
            ));
        }
        s
    }
}
