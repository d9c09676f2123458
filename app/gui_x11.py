"""X11 helpers of the window: is there a display, and the digit keys GGUI does not report.

Taichi 1.7's GGUI turns only letters, space, arrows and a few named keys into events;
the digits 1 / 2 / 3 (method keys) never arrive. KeyTap opens a second Xlib
connection, selects KeyPress on the GGUI window (X11 lets several clients listen to
a window's key events) and reads those digits itself. Where there is no X11 (Wayland
without XWayland, macOS, Windows) KeyTap.open() returns None and the panel's method
buttons remain.
"""
from __future__ import annotations

import ctypes
import ctypes.util
import os
import sys

KEY_PRESS = 2
KEY_PRESS_MASK = 1 << 0
XA_CARDINAL = 6
_XEVENT_SIZE = 192  # sizeof(XEvent): a union padded to 24 longs
_ERROR_HANDLER = ctypes.CFUNCTYPE(ctypes.c_int, ctypes.c_void_p, ctypes.c_void_p)
_ignore_errors = _ERROR_HANDLER(lambda dpy, ev: 0)  # a window vanishing mid-walk must not kill us


def _libx11():
    name = ctypes.util.find_library("X11") or "libX11.so.6"
    try:
        lib = ctypes.CDLL(name)
    except OSError:
        return None
    lib.XOpenDisplay.restype = ctypes.c_void_p
    lib.XOpenDisplay.argtypes = [ctypes.c_char_p]
    lib.XCloseDisplay.argtypes = [ctypes.c_void_p]
    lib.XDefaultRootWindow.restype = ctypes.c_ulong
    lib.XDefaultRootWindow.argtypes = [ctypes.c_void_p]
    lib.XQueryTree.argtypes = [ctypes.c_void_p, ctypes.c_ulong, ctypes.POINTER(ctypes.c_ulong),
                               ctypes.POINTER(ctypes.c_ulong), ctypes.POINTER(ctypes.POINTER(ctypes.c_ulong)),
                               ctypes.POINTER(ctypes.c_uint)]
    lib.XFetchName.argtypes = [ctypes.c_void_p, ctypes.c_ulong, ctypes.POINTER(ctypes.c_char_p)]
    lib.XFree.argtypes = [ctypes.c_void_p]
    lib.XInternAtom.restype = ctypes.c_ulong
    lib.XInternAtom.argtypes = [ctypes.c_void_p, ctypes.c_char_p, ctypes.c_int]
    lib.XGetWindowProperty.argtypes = [ctypes.c_void_p, ctypes.c_ulong, ctypes.c_ulong, ctypes.c_long,
                                       ctypes.c_long, ctypes.c_int, ctypes.c_ulong,
                                       ctypes.POINTER(ctypes.c_ulong), ctypes.POINTER(ctypes.c_int),
                                       ctypes.POINTER(ctypes.c_ulong), ctypes.POINTER(ctypes.c_ulong),
                                       ctypes.POINTER(ctypes.c_void_p)]
    lib.XSelectInput.argtypes = [ctypes.c_void_p, ctypes.c_ulong, ctypes.c_long]
    lib.XPending.argtypes = [ctypes.c_void_p]
    lib.XNextEvent.argtypes = [ctypes.c_void_p, ctypes.c_void_p]
    lib.XLookupString.argtypes = [ctypes.c_void_p, ctypes.c_char_p, ctypes.c_int,
                                  ctypes.POINTER(ctypes.c_ulong), ctypes.c_void_p]
    lib.XFlush.argtypes = [ctypes.c_void_p]
    lib.XSetErrorHandler.restype = ctypes.c_void_p
    lib.XSetErrorHandler.argtypes = [_ERROR_HANDLER]
    return lib


def display_problem() -> str | None:
    """Why a window cannot open here (one phrase), or None. Checked before GLFW, which exits
    the process when it finds no display."""
    if sys.platform != "linux":
        return None
    if not os.environ.get("DISPLAY"):
        if os.environ.get("WAYLAND_DISPLAY"):
            return None  # GLFW may still manage through XWayland; let the window say
        return "no display to open the window on (DISPLAY is not set)"
    lib = _libx11()
    if lib is None:
        return "no X11 client library (libX11.so.6) to reach the display"
    dpy = lib.XOpenDisplay(None)
    if not dpy:
        return f"cannot open the display DISPLAY={os.environ.get('DISPLAY')}"
    lib.XCloseDisplay(dpy)
    return None


class KeyTap:
    """Key presses of one top-level window (found by title and process id), read over our own connection."""

    def __init__(self, lib, dpy, title: str, keys: str):
        self.lib, self.dpy, self.title, self.keys = lib, dpy, title.encode(), set(keys)
        self.window = None
        self._pid_atom = lib.XInternAtom(dpy, b"_NET_WM_PID", 1)
        self._event = ctypes.create_string_buffer(_XEVENT_SIZE)
        self._chars = ctypes.create_string_buffer(16)
        self._keysym = ctypes.c_ulong()

    @classmethod
    def open(cls, title: str, keys: str = "123"):
        if sys.platform != "linux" or not os.environ.get("DISPLAY"):
            return None
        lib = _libx11()
        if lib is None:
            return None
        dpy = lib.XOpenDisplay(None)
        if not dpy:
            return None
        return cls(lib, dpy, title, keys)

    def _find(self):
        lib, dpy = self.lib, self.dpy
        stack, found = [lib.XDefaultRootWindow(dpy)], []
        while stack:
            w = stack.pop()
            name = ctypes.c_char_p()
            if lib.XFetchName(dpy, w, ctypes.byref(name)) and name.value is not None:
                if name.value == self.title:
                    found.append(w)
                lib.XFree(name)
            root, parent = ctypes.c_ulong(), ctypes.c_ulong()
            children, n = ctypes.POINTER(ctypes.c_ulong)(), ctypes.c_uint()
            if lib.XQueryTree(dpy, w, ctypes.byref(root), ctypes.byref(parent), ctypes.byref(children),
                              ctypes.byref(n)):
                stack.extend(children[i] for i in range(n.value))
                if children:
                    lib.XFree(children)
        for w in found:  # ours if it carries our pid, else the only one with the title
            if self._pid(w) == os.getpid():
                return w
        return found[0] if len(found) == 1 else None

    def _pid(self, w):
        if not self._pid_atom:
            return None
        typ, fmt, nitems, after, prop = (ctypes.c_ulong(), ctypes.c_int(), ctypes.c_ulong(), ctypes.c_ulong(),
                                         ctypes.c_void_p())
        ok = self.lib.XGetWindowProperty(self.dpy, w, self._pid_atom, 0, 1, 0, XA_CARDINAL, ctypes.byref(typ),
                                         ctypes.byref(fmt), ctypes.byref(nitems), ctypes.byref(after),
                                         ctypes.byref(prop))
        pid = None
        if ok == 0 and prop.value and nitems.value == 1 and fmt.value == 32:
            pid = ctypes.cast(prop, ctypes.POINTER(ctypes.c_ulong))[0]
        if prop.value:
            self.lib.XFree(prop)
        return pid

    def poll(self) -> list:
        """The watched keys pressed since the last call, as characters."""
        lib = self.lib
        prev = lib.XSetErrorHandler(_ignore_errors)  # X errors of our requests arrive during these calls
        try:
            return self._poll()
        finally:
            lib.XSetErrorHandler(ctypes.cast(prev, _ERROR_HANDLER) if prev else None)

    def _poll(self) -> list:
        lib, dpy = self.lib, self.dpy
        if dpy is None:
            return []
        if self.window is None:
            self.window = self._find()
            if self.window is None:
                return []
            lib.XSelectInput(dpy, self.window, KEY_PRESS_MASK)
            lib.XFlush(dpy)
        out = []
        while lib.XPending(dpy):
            lib.XNextEvent(dpy, self._event)
            if ctypes.c_int.from_buffer(self._event).value != KEY_PRESS:
                continue
            n = lib.XLookupString(self._event, self._chars, 15, ctypes.byref(self._keysym), None)
            ch = self._chars.raw[:n].decode("latin-1")
            if ch in self.keys:
                out.append(ch)
        return out

    def close(self):
        if self.dpy:
            self.lib.XCloseDisplay(self.dpy)
            self.dpy = None
