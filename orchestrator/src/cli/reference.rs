//! The command line's reference page, `docs/src/cli.md`, generated from its own definition;
//! its tests hold the page to the definition, and every `guqin ...` line of the README and the
//! book to the parser.

use clap::CommandFactory;

use super::Cli;

/// The page, from `Cli`'s definition: each command's long help, subcommands after their parent.
pub fn markdown() -> String {
    let mut cmd = Cli::command().term_width(100);
    cmd.build();
    let mut out = String::from(
        "# Command-line reference\n\n\
         Generated from the command line's own definition (`orchestrator/src/cli/`) by\n\
         `GUQIN_WRITE_CLI_REFERENCE=1 cargo test --workspace --bin guqin reference`; a test\n\
         fails when this page differs from what the command line says of itself.\n",
    );
    section(&mut out, &mut cmd, "guqin");
    out
}

fn section(out: &mut String, cmd: &mut clap::Command, path: &str) {
    let help = cmd.render_long_help().to_string();
    let help: Vec<&str> = help.lines().map(str::trim_end).collect();
    out.push_str(&format!("\n## `{path}`\n\n```text\n{}\n```\n", help.join("\n").trim()));
    let names: Vec<String> =
        cmd.get_subcommands().filter(|s| s.get_name() != "help").map(|s| s.get_name().to_owned()).collect();
    for name in names {
        let sub = cmd.find_subcommand_mut(&name).expect("a listed subcommand");
        section(out, sub, &format!("{path} {name}"));
    }
}

#[cfg(test)]
mod tests {
    use std::path::{Path, PathBuf};

    use clap::Parser;
    use clap::error::ErrorKind;

    use super::*;

    fn repo() -> PathBuf {
        Path::new(env!("CARGO_MANIFEST_DIR")).parent().expect("the workspace").to_path_buf()
    }

    #[test]
    fn the_checked_in_reference_is_current() {
        let page = repo().join("docs/src/cli.md");
        let generated = markdown();
        if std::env::var_os("GUQIN_WRITE_CLI_REFERENCE").is_some() {
            std::fs::write(&page, &generated).expect("docs/src/cli.md written");
        }
        let checked_in = std::fs::read_to_string(&page).unwrap_or_default();
        assert!(
            checked_in == generated,
            "docs/src/cli.md is not what the command line says of itself: run \
             `GUQIN_WRITE_CLI_REFERENCE=1 cargo test --workspace --bin guqin reference` and commit it"
        );
    }

    /// The README and every page of the book but the generated one.
    fn pages() -> Vec<PathBuf> {
        let mut pages = vec![repo().join("README.md")];
        let book = repo().join("docs/src");
        let mut book: Vec<PathBuf> = std::fs::read_dir(&book)
            .expect("docs/src")
            .map(|e| e.expect("an entry").path())
            .filter(|p| p.extension().is_some_and(|e| e == "md") && !p.ends_with("cli.md"))
            .collect();
        book.sort();
        pages.extend(book);
        pages
    }

    /// A shown command line: where it is, and whether it is a whole line of a code block (which
    /// must parse as it is) or a command named in the text (which may leave out what it needs).
    struct Shown {
        at: String,
        line: String,
        whole: bool,
    }

    /// The `guqin ...` lines of a page: in code blocks (indented or fenced), with the lines of
    /// optional flags that continue them, and in inline code.
    fn shown(page: &Path) -> Vec<Shown> {
        let text = std::fs::read_to_string(page).expect("a page");
        let name = page.strip_prefix(repo()).unwrap_or(page).display().to_string();
        let mut found: Vec<Shown> = Vec::new();
        let mut fenced = false;
        for (n, raw) in text.lines().enumerate() {
            let at = format!("{name}:{}", n + 1);
            if raw.trim_start().starts_with("```") {
                fenced = !fenced;
                continue;
            }
            let in_block = fenced || raw.starts_with("    ");
            let code = raw.trim();
            if in_block {
                let command = code.strip_prefix("$ ").unwrap_or(code);
                if is_command(command) {
                    found.push(Shown { at, line: command.to_owned(), whole: true });
                } else if command.starts_with('[') && found.last().is_some_and(|s| s.whole && s.at.starts_with(&name)) {
                    // Optional flags continuing the line above.
                    let last = found.last_mut().expect("a line above");
                    last.line = format!("{} {command}", without_comment(&last.line));
                }
                continue;
            }
            for span in raw.split('`').skip(1).step_by(2) {
                if is_command(span) {
                    found.push(Shown { at: at.clone(), line: span.to_owned(), whole: false });
                }
            }
        }
        found
    }

    /// `guqin` and a subcommand or a flag (not `guqin` as a name in a table of processes).
    fn is_command(text: &str) -> bool {
        text.strip_prefix("guqin ").is_some_and(|rest| rest.starts_with(|c: char| c.is_ascii_lowercase() || c == '-'))
    }

    fn without_comment(line: &str) -> &str {
        line.split("  #").next().unwrap_or(line).trim_end()
    }

    /// Words as a shell splits them (quotes kept together, removed).
    fn words(line: &str) -> Vec<String> {
        let (mut out, mut word, mut quote, mut any) = (Vec::new(), String::new(), None, false);
        for c in line.chars() {
            match (quote, c) {
                (None, '"' | '\'') => (quote, any) = (Some(c), true),
                (Some(q), c) if c == q => quote = None,
                (None, c) if c.is_whitespace() => {
                    if any {
                        out.push(std::mem::take(&mut word));
                    }
                    any = false;
                }
                (_, c) => {
                    word.push(c);
                    any = true;
                }
            }
        }
        if any {
            out.push(word);
        }
        out
    }

    /// A placeholder of the synopsis (`N`, `SCORE`, `DIR`) as a value the parser takes.
    fn value(word: &str) -> String {
        let first = word.trim_end_matches("...").split('|').next().unwrap_or(word);
        match first {
            "N" | "S" | "X" | "SEED" | "SEEDS" | "MM" | "SECONDS" | "K" => "1".to_owned(),
            "P" | "PORT" => "7447".to_owned(),
            "ADDR:PORT" => "127.0.0.1:8765".to_owned(),
            other => other.to_owned(),
        }
    }

    /// The argument lists a synopsis line stands for: without its optional `[...]` groups, and
    /// with all of them (each group's first alternative); a plain line stands for itself.
    fn expansions(line: &str) -> Vec<Vec<String>> {
        let line = without_comment(line);
        let (mut bare, mut full, mut depth, mut group) = (String::new(), String::new(), 0, String::new());
        for c in line.chars() {
            match c {
                '[' => depth += 1,
                ']' if depth > 0 => {
                    depth -= 1;
                    if depth == 0 {
                        let first = group.split(" | ").next().unwrap_or("").to_owned();
                        full.push_str(&format!(" {first} "));
                        group.clear();
                    }
                }
                c if depth > 0 => group.push(c),
                c => {
                    bare.push(c);
                    full.push(c);
                }
            }
        }
        // A line run in the background (`guqin perform ... &`) is the command before the `&`.
        let args = |s: &str| words(s).iter().filter(|w| *w != "&").map(|w| value(w)).collect::<Vec<String>>();
        let (bare, full) = (args(&bare), args(&full));
        if bare == full { vec![bare] } else { vec![bare, full] }
    }

    #[test]
    fn every_command_line_in_the_readme_and_the_book_parses() {
        let mut failed = Vec::new();
        let mut checked = 0;
        for page in pages() {
            for s in shown(&page) {
                for args in expansions(&s.line) {
                    checked += 1;
                    if let Err(e) = Cli::try_parse_from(&args) {
                        // A command named in the text may leave out what it needs: a required
                        // argument, a flag's value, a subcommand. Nothing else.
                        let left_out = match e.kind() {
                            ErrorKind::MissingRequiredArgument
                            | ErrorKind::DisplayHelpOnMissingArgumentOrSubcommand => true,
                            ErrorKind::InvalidValue => e.to_string().contains("none was supplied"),
                            _ => false,
                        };
                        let named_only = !s.whole && left_out;
                        if !(named_only || matches!(e.kind(), ErrorKind::DisplayHelp | ErrorKind::DisplayVersion)) {
                            let why = e.to_string().lines().next().unwrap_or("").to_owned();
                            failed.push(format!("{}: `{}`: {why}", s.at, args.join(" ")));
                        }
                    }
                }
            }
        }
        assert!(checked > 50, "only {checked} command lines found");
        assert!(failed.is_empty(), "command lines the parser refuses:\n{}", failed.join("\n"));
    }

    #[test]
    fn a_synopsis_stands_for_its_bare_and_its_full_form() {
        let e = expansions("guqin perform SCORE [--trials N] [--listen twin|mic]   # a comment");
        assert_eq!(e[0], ["guqin", "perform", "SCORE"]);
        assert_eq!(e[1], ["guqin", "perform", "SCORE", "--trials", "1", "--listen", "twin"]);
        assert_eq!(words(r#"guqin import a.xml --tuning "1=F 正调定弦""#)[3], "--tuning");
        assert_eq!(words(r#"guqin import a.xml --tuning "1=F 正调定弦""#)[4], "1=F 正调定弦");
        assert!(Cli::try_parse_from(["guqin", "perform", "x.toml", "--no-such-flag"]).is_err());
    }
}
