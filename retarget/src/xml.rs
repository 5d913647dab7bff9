//! A small owned XML tree with MJCF's `<include file=...>` expanded in place, each element keeping
//! the file and line it came from (for error messages).

use std::path::{Path, PathBuf};
use std::sync::Arc;

use crate::error::{MjcfError, SourceLocation};

/// Deeper include nesting than this is taken as a cycle (a file including itself through others).
const MAX_INCLUDE_DEPTH: usize = 32;

/// One XML element.
#[derive(Debug, Clone)]
pub(crate) struct Element {
    pub name: String,
    pub attrs: Vec<(String, String)>,
    pub children: Vec<Element>,
    pub at: SourceLocation,
}

impl Element {
    pub fn attr(&self, name: &str) -> Option<&str> {
        self.attrs
            .iter()
            .find(|(k, _)| k == name)
            .map(|(_, v)| v.as_str())
    }
}

/// Reads `path` and expands its includes; the root must be `<mujoco>`.
pub(crate) fn load_file(path: &Path) -> Result<Element, MjcfError> {
    let text = std::fs::read_to_string(path).map_err(|source| MjcfError::Io {
        file: path.to_path_buf(),
        source,
    })?;
    parse_document(&text, path, 0)
}

/// Parses `text` as if it were the file `path` (includes resolve against `path`'s folder).
pub(crate) fn load_str(text: &str, path: &Path) -> Result<Element, MjcfError> {
    parse_document(text, path, 0)
}

fn parse_document(text: &str, path: &Path, depth: usize) -> Result<Element, MjcfError> {
    let doc = roxmltree::Document::parse(text).map_err(|e| MjcfError::Xml {
        file: path.to_path_buf(),
        message: e.to_string(),
    })?;
    let file = Arc::new(path.to_path_buf());
    let root = doc.root_element();
    let at = location(&doc, &root, &file);
    if root.tag_name().name() != "mujoco" {
        return Err(MjcfError::Invalid {
            at,
            element: root.tag_name().name().to_string(),
            reason: "the root element of an MJCF file must be <mujoco>".to_string(),
        });
    }
    convert(&doc, root, &file, depth)
}

fn location(
    doc: &roxmltree::Document<'_>,
    node: &roxmltree::Node<'_, '_>,
    file: &Arc<PathBuf>,
) -> SourceLocation {
    SourceLocation {
        file: file.clone(),
        line: doc.text_pos_at(node.range().start).row,
    }
}

fn convert(
    doc: &roxmltree::Document<'_>,
    node: roxmltree::Node<'_, '_>,
    file: &Arc<PathBuf>,
    depth: usize,
) -> Result<Element, MjcfError> {
    let mut children = Vec::new();
    for child in node.children().filter(|c| c.is_element()) {
        if child.tag_name().name() == "include" {
            children.extend(expand_include(doc, child, file, depth)?);
        } else {
            children.push(convert(doc, child, file, depth)?);
        }
    }
    Ok(Element {
        name: node.tag_name().name().to_string(),
        attrs: node
            .attributes()
            .map(|a| (a.name().to_string(), a.value().to_string()))
            .collect(),
        children,
        at: location(doc, &node, file),
    })
}

/// The children of the included file's `<mujoco>` root, expanded recursively.
fn expand_include(
    doc: &roxmltree::Document<'_>,
    node: roxmltree::Node<'_, '_>,
    file: &Arc<PathBuf>,
    depth: usize,
) -> Result<Vec<Element>, MjcfError> {
    let at = location(doc, &node, file);
    let invalid = |reason: String| MjcfError::Invalid {
        at: at.clone(),
        element: "include".to_string(),
        reason,
    };
    let Some(name) = node.attribute("file") else {
        return Err(invalid("missing attribute 'file'".to_string()));
    };
    if depth >= MAX_INCLUDE_DEPTH {
        return Err(invalid(format!(
            "includes nested deeper than {MAX_INCLUDE_DEPTH} (an include cycle?) at '{name}'"
        )));
    }
    let dir = file.parent().unwrap_or_else(|| Path::new("."));
    let path = dir.join(name);
    let text = std::fs::read_to_string(&path).map_err(|source| MjcfError::Io {
        file: path.clone(),
        source,
    })?;
    let included = parse_document(&text, &path, depth + 1)?;
    if included.children.is_empty() {
        return Err(invalid(format!("'{name}' inserts no element")));
    }
    Ok(included.children)
}
