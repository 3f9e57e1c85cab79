"""What the suite's vendor_<environment>.py scripts share: dm_control's suite XML with its
``./common/*.xml`` includes inlined, and the licence header each vendored file carries."""

from __future__ import annotations

from importlib.metadata import version

from lxml import etree

DM_CONTROL = version("dm_control")

LICENCE = """
Copyright 2017 The dm_control Authors.

Licensed under the Apache License, Version 2.0 (the "License"); you may not use this file
except in compliance with the License. You may obtain a copy of the License at

    http://www.apache.org/licenses/LICENSE-2.0

Unless required by applicable law or agreed to in writing, software distributed under the
License is distributed on an "AS IS" BASIS, WITHOUT WARRANTIES OR CONDITIONS OF ANY KIND,
either express or implied. See the License for the specific language governing permissions and
limitations under the License.
"""


def inlined(xml: bytes | str, assets: dict) -> etree._Element:
  """The root of ``xml`` with each ``<include file=...>`` replaced by the children of
  ``assets[file]`` (comments dropped)."""
  parser = etree.XMLParser(remove_blank_text=True)
  root = etree.XML(xml.encode() if isinstance(xml, str) else xml, parser)
  for include in root.findall("include"):
    included = etree.XML(assets[include.attrib["file"]], parser)
    position = list(root).index(include)
    root.remove(include)
    for offset, child in enumerate(c for c in included if not isinstance(c, etree._Comment)):
      root.insert(position + offset, child)
  assert not root.findall(".//include"), "nested includes"
  return root


def serialised(root: etree._Element, header: str) -> bytes:
  """``root`` as a pretty-printed XML file whose first comment is ``header`` then ``LICENCE``."""
  root.addprevious(etree.Comment(header + LICENCE))
  return etree.tostring(root.getroottree(), pretty_print=True)
