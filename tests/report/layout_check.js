// The report page's layout as a reader meets it: every pair of text boxes that overlap, and everything clipped
// (text beyond the page's width, or hidden behind a sideways scroll). Run in the page by Playwright.
() => {
  const boxes = [];
  const walker = document.createTreeWalker(document.body, NodeFilter.SHOW_TEXT);
  while (walker.nextNode()) {
    const node = walker.currentNode;
    const text = node.textContent.trim();
    if (!text) continue;
    const range = document.createRange();
    range.selectNodeContents(node);
    for (const r of range.getClientRects()) {
      if (r.width > 0.5 && r.height > 0.5) boxes.push({ left: r.left, right: r.right, top: r.top + window.scrollY,
                                                        bottom: r.bottom + window.scrollY, text: text.slice(0, 50) });
    }
  }
  boxes.sort((a, b) => a.top - b.top);
  const overlaps = [];
  for (let i = 0; i < boxes.length; i++) {
    for (let j = i + 1; j < boxes.length && boxes[j].top < boxes[i].bottom - 1; j++) {
      const a = boxes[i], b = boxes[j];
      const x = Math.min(a.right, b.right) - Math.max(a.left, b.left);
      const y = Math.min(a.bottom, b.bottom) - Math.max(a.top, b.top);
      if (x > 1 && y > 1) overlaps.push(`${a.text} / ${b.text}`);
    }
  }
  const width = document.documentElement.clientWidth;
  const clipped = boxes.filter((b) => b.right > width + 0.5 || b.left < -0.5).map((b) => `beyond the page: ${b.text}`);
  for (const el of document.querySelectorAll("body *")) {
    const style = getComputedStyle(el);
    if (style.overflowX !== "visible" && el.scrollWidth > el.clientWidth + 1) {
      const where = el.closest("[id]");
      clipped.push(`behind a scroll: ${where ? where.id : el.tagName} (${el.scrollWidth} px of content in ${el.clientWidth})`);
    }
  }
  return { boxes: boxes.length, overlaps, clipped };
}
