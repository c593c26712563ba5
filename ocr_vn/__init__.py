"""OCR-VN: the value network and its trainer. Imports nothing heavy, so `ocr_vn.runtime` stays light."""
