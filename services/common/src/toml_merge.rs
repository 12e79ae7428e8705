//! Overrides merged into a TOML config, table by table: a table in `over` is merged into
//! the table of the same key in `base`; any other value replaces `base`'s.

/// Merges `over` into `base` in place.
pub fn merge(base: &mut toml::Table, over: &toml::Table) {
    for (k, v) in over {
        match (base.get_mut(k), v) {
            (Some(toml::Value::Table(b)), toml::Value::Table(o)) => merge(b, o),
            (_, v) => {
                base.insert(k.clone(), v.clone());
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn tables_merge_values_replace() {
        let mut base: toml::Table = toml::from_str("a = 1\n[t]\nx = 1\ny = 2\n[u]\nz = 3\n").unwrap();
        let over: toml::Table = toml::from_str("a = 5\nu = 7\n[t]\ny = 9\nw = 4\n").unwrap();
        merge(&mut base, &over);
        let want: toml::Table = toml::from_str("a = 5\nu = 7\n[t]\nx = 1\ny = 9\nw = 4\n").unwrap();
        assert_eq!(base, want);
    }
}
